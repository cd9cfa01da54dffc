//! Shared helpers for the integration tests.

use std::path::PathBuf;

/// Path of a file in the repository, from the integration-test crate.
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

/// The `companion` binary of this build (`cargo test --workspace` builds it beside the tests).
pub fn companion_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>/deps");
    let bin = dir.join("companion");
    assert!(
        bin.is_file(),
        "{} is missing: build it first (cargo build --release -p companion), or run the whole suite with cargo test --workspace --release",
        bin.display()
    );
    bin
}

pub mod autopilots;
pub mod flights;
pub mod forgery;
pub mod fuzz;
pub mod sitl_client;

/// Set (to 1) where every test dependency must be present, as in CI: a test that would skip
/// fails instead, so a missing dependency never passes as a green test.
pub const REQUIRE_ENV: &str = "VSHAPE_REQUIRE";

/// A test cannot run here because `why`: one line on stderr, or a failure under
/// [`REQUIRE_ENV`].
pub fn require(why: &str) {
    if std::env::var(REQUIRE_ENV).is_ok_and(|v| v == "1") {
        panic!("{why} (and {REQUIRE_ENV}=1 says it must be here)");
    }
    eprintln!("SKIPPED: {why}");
}

/// A Python virtual environment under the build directory with `packages` installed, created
/// on first use. `None` (after saying why, see [`require`]) when the package registry cannot
/// be reached, so a test that needs it skips there and only there; any other failure panics.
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
            let first = err.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            require(&format!(
                "the Python package registry is unreachable, cannot install {packages:?}: {first}"
            ));
            return None;
        }
        panic!("pip install {packages:?} failed:\n{err}");
    }
    std::fs::write(&stamp, "").unwrap();
    Some(python)
}
