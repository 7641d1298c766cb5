//! `manifest.json` beside each shard's outputs: what config and binary made
//! them, which runs and seeds they hold, and a checksum of every file, so that
//! `estlab aggregate` can refuse shards that do not belong together and tell
//! a finished shard from a missing or broken one.

use estlab_sim::Experiment;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Read as _;
use std::path::Path;

/// The file name.
pub const FILE: &str = "manifest.json";

/// One output file of a shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSum {
    /// Its name in the shard directory.
    pub name: String,
    /// Its size.
    pub bytes: u64,
    /// SHA-256 of its bytes, hex.
    pub sha256: String,
}

/// What one shard was and wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    /// `CARGO_PKG_VERSION` of the binary.
    pub estlab_version: String,
    /// The git commit it was built from (`unknown` outside a checkout).
    pub commit: String,
    /// The experiment's name.
    pub experiment: String,
    /// SHA-256 of the resolved, checked experiment (overrides applied).
    pub config_sha256: String,
    /// `I` of `I/N`.
    pub shard: u64,
    /// `N`.
    pub shards: u64,
    /// The experiment's runs in all shards.
    pub runs_total: u64,
    /// The base seed (run `r` uses `base_seed + r`).
    pub base_seed: u64,
    /// The runs of this shard, `[first, end)`.
    pub runs: [u64; 2],
    /// Rows of `runs.parquet`.
    pub rows: u64,
    /// Every file of the shard directory but this one.
    pub files: Vec<FileSum>,
}

/// The binary's commit, from `build.rs`.
pub fn commit() -> &'static str {
    env!("ESTLAB_COMMIT")
}

/// SHA-256 of the checked experiment (its `Debug` form: every resolved field,
/// the plant, scenarios, estimators and their parameters, runs and seed).
pub fn config_hash(exp: &Experiment) -> String {
    hex(&Sha256::digest(format!("{exp:?}").as_bytes()))
}

/// The first 12 characters of a hash (of whatever a manifest file holds: it
/// is read from disk, so never sliced by bytes).
fn short(h: &str) -> String {
    h.chars().take(12).collect()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Size and SHA-256 of `path`, recorded under `name`.
pub fn file_sum(path: &Path, name: &str) -> std::io::Result<FileSum> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        bytes += k as u64;
    }
    Ok(FileSum {
        name: name.to_string(),
        bytes,
        sha256: hex(&h.finalize()),
    })
}

impl Manifest {
    /// The manifest of shard `i` of `n` of `exp` whose files are at the given
    /// (staged) paths.
    pub fn new(
        exp: &Experiment,
        (i, n): (u64, u64),
        runs: std::ops::Range<u64>,
        rows: u64,
        files: &[(&Path, &str)],
    ) -> std::io::Result<Self> {
        Ok(Self {
            estlab_version: env!("CARGO_PKG_VERSION").to_string(),
            commit: commit().to_string(),
            experiment: exp.name.clone(),
            config_sha256: config_hash(exp),
            shard: i,
            shards: n,
            runs_total: exp.runs,
            base_seed: exp.seed,
            runs: [runs.start, runs.end],
            rows,
            files: files
                .iter()
                .map(|(p, name)| file_sum(p, name))
                .collect::<Result<_, _>>()?,
        })
    }

    /// Reads `dir/manifest.json`.
    pub fn read(dir: &Path) -> Result<Self, String> {
        let path = dir.join(FILE);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Writes it to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text + "\n")
    }

    /// Checks that every file in `dir` still has the recorded size and
    /// checksum; the first one that does not, with why.
    pub fn verify(&self, dir: &Path) -> Result<(), String> {
        for f in &self.files {
            let path = dir.join(&f.name);
            let now = file_sum(&path, &f.name).map_err(|e| format!("{}: {e}", path.display()))?;
            if now.bytes != f.bytes || now.sha256 != f.sha256 {
                return Err(format!(
                    "{}: {} bytes, SHA-256 {}…, but the manifest says {} bytes, {}…",
                    path.display(),
                    now.bytes,
                    short(&now.sha256),
                    f.bytes,
                    short(&f.sha256)
                ));
            }
        }
        Ok(())
    }

    /// What must agree between shards to be merged: config (with the run
    /// count and base seed it was planned for, the usual reasons two differ),
    /// version, commit.
    pub fn origin(&self) -> String {
        format!(
            "config {}… for {} runs from seed {}, estlab {} ({})",
            short(&self.config_sha256),
            self.runs_total,
            self.base_seed,
            self.estlab_version,
            self.commit
        )
    }
}
