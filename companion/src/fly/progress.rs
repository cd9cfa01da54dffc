//! A long run's progress line on stderr.

use super::record::FlightRecord;
use std::time::{Duration, Instant};

/// Shows a long run's progress on stderr: one line rewritten in place on a terminal, a log
/// line every ten seconds otherwise.
pub(crate) struct ProgressLine {
    tty: bool,
    next: Instant,
}

impl ProgressLine {
    pub(crate) fn new() -> Self {
        use std::io::IsTerminal;
        Self {
            tty: std::io::stderr().is_terminal(),
            next: Instant::now(),
        }
    }

    pub(super) fn show(&mut self, rec: &FlightRecord) {
        if Instant::now() >= self.next {
            self.show_line(&rec.progress().line());
        }
    }

    pub(crate) fn show_line(&mut self, line: &str) {
        let now = Instant::now();
        if now < self.next {
            return;
        }
        if self.tty {
            crate::err!("\r{line}\x1b[K");
            self.next = now + Duration::from_millis(500);
        } else {
            tracing::info!("{line}");
            self.next = now + Duration::from_secs(10);
        }
    }

    pub(crate) fn done(&self) {
        if self.tty {
            crate::errln!();
        }
    }
}
