//! Shared helpers for the integration tests.

use std::path::PathBuf;

/// Path of a file in the repository, from the integration-test crate.
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

pub mod sitl_client;
