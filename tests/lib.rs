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
pub mod scratch;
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

#[path = "venv.rs"]
mod venv;

/// A Python virtual environment under the build directory with `packages` installed, created
/// on first use. `None` (after saying why, see [`require`]) when python3 or the package
/// registry is missing, so a test that needs it skips there and only there; any other failure
/// panics. `base` is the test's `CARGO_TARGET_TMPDIR`.
pub fn python_venv(base: &str, name: &str, packages: &[&str]) -> Option<PathBuf> {
    match venv::create(std::path::Path::new(base), name, packages) {
        Ok(python) => Some(python),
        Err(why) => {
            require(&why.to_string());
            None
        }
    }
}
