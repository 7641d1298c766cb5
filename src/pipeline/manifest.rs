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

/// SHA-256 of a canonical serialisation of the experiment: the experiment
/// file's YAML as data (every mapping's keys sorted, scalars in one spelling,
/// so comments, layout and key order do not count), the resolved runs, seed,
/// steps and filter step that command-line flags may override, and the data of
/// every replayed log (its time, measured, input and reference columns, as the
/// bits of each value). Nothing in it depends on a Rust type's `Debug` output.
pub fn config_hash(exp: &Experiment) -> String {
    let mut h = Sha256::new();
    h.update(b"estlab experiment, canonical form 1\n");
    // A file that no longer parses as YAML cannot have been checked; hash its
    // text so the hash still differs from every parsed file's.
    match serde_yaml::from_str::<serde_yaml::Value>(&exp.source.0) {
        Ok(doc) => {
            let mut text = String::new();
            canonical_yaml(&doc, &mut text);
            h.update(text.as_bytes());
        }
        Err(_) => h.update(exp.source.0.as_bytes()),
    }
    h.update(
        format!(
            "\nruns={}\nseed={}\nsteps={}\ndt={:e}\n",
            exp.runs, exp.seed, exp.steps, exp.dt
        )
        .as_bytes(),
    );
    for sc in &exp.scenarios {
        let Some(log) = &sc.log else { continue };
        h.update(format!("log of {}: {} rows\n", sc.name, log.t.len()).as_bytes());
        let columns = std::iter::once(&log.t)
            .chain(&log.measured)
            .chain(&log.input)
            .chain(log.reference.iter().map(|r| &r.2));
        for c in columns {
            for v in c {
                h.update(v.to_bits().to_le_bytes());
            }
        }
    }
    hex(&h.finalize())
}

/// Writes `v` in one canonical spelling: mappings as `{k:v,...}` with their
/// keys sorted by their own canonical form, sequences as `[a,b]`, strings
/// quoted, numbers by their value (`10`, `10.0` and `1e1` are one number),
/// tags kept.
fn canonical_yaml(v: &serde_yaml::Value, out: &mut String) {
    use serde_yaml::Value;
    match v {
        Value::Null => out.push('~'),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => match (n.as_i64(), n.as_u64(), n.as_f64()) {
            (Some(i), _, _) => out.push_str(&i.to_string()),
            (None, Some(u), _) => out.push_str(&u.to_string()),
            // An integral float below 2^53 is spelt as the integer it equals.
            (None, None, Some(f)) if f.fract() == 0.0 && f.abs() < 9_007_199_254_740_992.0 => {
                out.push_str(&(f as i64).to_string())
            }
            (None, None, Some(f)) => out.push_str(&format!("{f:e}")),
            (None, None, None) => out.push_str(&n.to_string()),
        },
        Value::String(s) => out.push_str(&format!("{s:?}")),
        Value::Sequence(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical_yaml(item, out);
            }
            out.push(']');
        }
        Value::Mapping(m) => {
            let mut entries: Vec<(String, String)> = m
                .iter()
                .map(|(k, v)| {
                    let (mut ks, mut vs) = (String::new(), String::new());
                    canonical_yaml(k, &mut ks);
                    canonical_yaml(v, &mut vs);
                    (ks, vs)
                })
                .collect();
            entries.sort();
            out.push('{');
            for (i, (k, v)) in entries.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(k);
                out.push(':');
                out.push_str(v);
            }
            out.push('}');
        }
        Value::Tagged(t) => {
            out.push_str(&format!("!{}", t.tag));
            canonical_yaml(&t.value, out);
        }
    }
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

#[cfg(test)]
mod tests {
    use super::config_hash;
    use estlab_sim::{Experiment, Registry, config};
    use std::path::Path;

    fn exp(text: &str) -> Experiment {
        config::parse_in("hash", text, &Registry::builtin(), Path::new("."))
            .unwrap_or_else(|p| panic!("{p:?}"))
    }

    const BASE: &str = "description: hash\nruns: 3\nseed: 7\nestimators: [ekf-analytic, ukf]\nrates: { filter_hz: 50, sensor_hz: 10 }\nscenarios:\n  - name: kick\n    events: [ { kick: { t: 1.0, delta_omega: 2.0 } } ]\n";

    #[test]
    fn comments_layout_key_order_and_number_spelling_do_not_change_the_hash() {
        let h = config_hash(&exp(BASE));
        let same = "# a comment\nseed: 7\nrates:\n  sensor_hz: 10.0   # spelt as a float\n  filter_hz: 50\nestimators:\n  - ekf-analytic\n  - ukf\ndescription: \"hash\"\nruns: 3\nscenarios:\n  - events:\n      - kick: { delta_omega: 2, t: 1 }\n    name: kick\n";
        assert_eq!(config_hash(&exp(same)), h);
        assert_eq!(config_hash(&exp(&same.replace("10.0", "1e1"))), h);
        assert_eq!(
            config_hash(&exp(BASE)),
            h,
            "the hash is a function of the input"
        );
        assert_eq!(h.len(), 64);
    }

    #[test]
    fn every_resolved_field_a_run_depends_on_changes_the_hash() {
        let h = config_hash(&exp(BASE));
        for other in [
            BASE.replace("seed: 7", "seed: 8"),
            BASE.replace("ukf]", "ckf]"),
            BASE.replace("sensor_hz: 10", "sensor_hz: 25"),
            BASE.replace("description: hash", "description: hash 2"),
            BASE.replace("delta_omega: 2.0", "delta_omega: 2.5"),
        ] {
            assert_ne!(config_hash(&exp(&other)), h, "{other}");
        }
        // A command-line override of the run count is part of the hash.
        let mut more = exp(BASE);
        more.runs = 4;
        assert_ne!(config_hash(&more), h);
    }
}
