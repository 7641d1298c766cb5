//! Shared by this package's integration tests.

/// This package's directory, from cargo at run time. A test binary reused from
/// a clone elsewhere (one target directory shared by clones, as `.ci/run` does)
/// has the other clone's `env!("CARGO_MANIFEST_DIR")` compiled in; cargo sets
/// the variable for every test it runs.
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}
