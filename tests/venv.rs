//! Python virtual environments under a build directory, created on first use and reused.
//! One file shared by the integration tests (`integration_tests::python_venv`) and the
//! benchmarks that drive Python (`companion/benches/anchor`), included by path.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Why no venv could be made: only these two are skips; any other failure panics.
#[derive(Debug)]
pub enum Missing {
    Python(String),
    Registry(String),
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Missing::Python(why) => write!(f, "python3 is not available ({why})"),
            Missing::Registry(why) => {
                write!(f, "the Python package registry is unreachable: {why}")
            }
        }
    }
}

fn first_line(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    text.lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_owned()
}

/// `base/venv-NAME` with `packages` installed; its python.
pub fn create(base: &Path, name: &str, packages: &[&str]) -> Result<PathBuf, Missing> {
    let dir = base.join(format!("venv-{name}"));
    let python = dir.join("bin").join("python");
    let stamp = dir.join(".installed");
    if stamp.exists() {
        return Ok(python);
    }
    let made = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&dir)
        .output()
        .map_err(|e| Missing::Python(e.to_string()))?;
    assert!(
        made.status.success(),
        "python3 -m venv {} failed: {}",
        dir.display(),
        first_line(&made.stderr)
    );
    let pip = Command::new(&python)
        .args(["-m", "pip", "install", "--disable-pip-version-check", "-q"])
        .args(packages)
        .output()
        .expect("run pip");
    if !pip.status.success() {
        let err = String::from_utf8_lossy(&pip.stderr);
        let unreachable = [
            "NewConnectionError",
            "Max retries exceeded",
            "Temporary failure in name resolution",
            "Network is unreachable",
            "Could not find a version that satisfies",
            "No matching distribution",
        ]
        .iter()
        .any(|s| err.contains(s));
        if unreachable {
            return Err(Missing::Registry(format!(
                "cannot install {packages:?}: {}",
                first_line(&pip.stderr)
            )));
        }
        panic!("pip install {packages:?} failed:\n{err}");
    }
    std::fs::write(&stamp, "").unwrap();
    Ok(python)
}
