//! Shared helpers for the integration tests.

use std::path::PathBuf;

/// Path of a file in the repository, from the integration-test crate.
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

pub mod flights;
pub mod sitl_client;

/// A Python virtual environment under the build directory with `packages` installed, created
/// on first use. `None` (after saying why) when the package registry cannot be reached, so a
/// test that needs it skips there and only there; any other failure panics.
/// `base` is the test's `CARGO_TARGET_TMPDIR`.
pub fn python_venv(base: &str, name: &str, packages: &[&str]) -> Option<PathBuf> {
    use std::process::Command;
    let dir = PathBuf::from(base).join(format!("venv-{name}"));
    let python = dir.join("bin").join("python");
    let stamp = dir.join(".installed");
    if stamp.exists() {
        return Some(python);
    }
    let ok = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&dir)
        .status()
        .expect("python3 must be installed to run this test");
    assert!(ok.success(), "python3 -m venv {} failed", dir.display());
    let out = Command::new(&python)
        .args(["-m", "pip", "install", "--disable-pip-version-check", "-q"])
        .args(packages)
        .output()
        .expect("run pip");
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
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
            eprintln!(
                "SKIPPED: the Python package registry is unreachable, cannot install {packages:?}:\n{err}"
            );
            return None;
        }
        panic!("pip install {packages:?} failed:\n{err}");
    }
    std::fs::write(&stamp, "").unwrap();
    Some(python)
}
