//! Test output directories that do not pile up: a run of the suite writes gigabytes (flight
//! records, tlogs, autopilot logs), and directories named by process id would otherwise stay
//! in the system's temporary directory after every run.

use std::ops::Deref;
use std::path::{Path, PathBuf};

/// A test's directory under the system's temporary one, `<prefix>-<pid>-<name>`: emptied when
/// made, removed when dropped, except while a test fails, when it stays for a look at what
/// the run wrote (and stderr says where).
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl Scratch {
    /// The directory, absent until the test writes it.
    pub fn new(prefix: &str, name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("{prefix}-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Self(d)
    }

    /// The directory, made.
    pub fn made(prefix: &str, name: &str) -> Self {
        let s = Self::new(prefix, name);
        std::fs::create_dir_all(&s.0)
            .unwrap_or_else(|e| panic!("cannot make {}: {e}", s.0.display()));
        s
    }
}

impl Deref for Scratch {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            if self.0.exists() {
                eprintln!("test output kept: {}", self.0.display());
            }
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
