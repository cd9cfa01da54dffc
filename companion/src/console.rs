//! Lines for the person at the terminal that never stop what the process is doing: a stdout
//! or stderr that was closed (`companion fly ... 2>&1 | head`, a `tee` that was killed) loses
//! them and nothing else, where `print!` and `eprint!` panic, with vehicles in the air.
//! Everything a run produces is in its run directory as well.

use std::fmt::Arguments;
use std::io::Write;

/// Writes to stdout, ignoring a failure to.
pub fn out(args: Arguments) {
    let _ = std::io::stdout().write_fmt(args);
}

/// Writes to stderr, ignoring a failure to.
pub fn err(args: Arguments) {
    let _ = std::io::stderr().write_fmt(args);
}

/// `println!` that ignores a closed stdout ([`out`]).
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => { $crate::console::out(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprintln!` that ignores a closed stderr ([`err`]).
#[macro_export]
macro_rules! errln {
    () => { $crate::console::err(format_args!("\n")) };
    ($($t:tt)*) => { $crate::console::err(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprint!` that ignores a closed stderr ([`err`]).
#[macro_export]
macro_rules! err {
    ($($t:tt)*) => { $crate::console::err(format_args!($($t)*)) };
}

/// The tracing subscriber of the binaries, on stderr. A log line that cannot be written is
/// dropped: by default the subscriber reports such a failure with `eprintln!`, which panics
/// when stderr is closed, in whichever task logged (the bundled SITL's, or the flight's).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .log_internal_errors(false)
        .init();
}
