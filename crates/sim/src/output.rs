//! Writing outputs so that an interrupted or failed run leaves the previous ones
//! intact: every file is written under a temporary name beside its final place and
//! renamed into place only when the whole experiment succeeded.
//!
//! Temporary names carry the process id and a counter, so two experiments on the
//! same folder never write the same file; the commit (a handful of renames) holds
//! an exclusive lock on `<dir>/.estlab.lock`, so the later commit wins whole.

use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A set of files being written.
#[derive(Debug, Default)]
pub struct Staging {
    files: Mutex<Vec<(PathBuf, PathBuf)>>,
    committed: bool,
}

/// Prefix of every temporary file (so stale ones can be recognised).
pub const TEMP_PREFIX: &str = ".estlab-tmp-";

impl Staging {
    /// An empty staging area.
    pub fn new() -> Self {
        Self::default()
    }

    /// A temporary path for `final_path`, in the same directory (created if
    /// needed), to be renamed onto `final_path` by [`commit`](Self::commit).
    pub fn stage(&self, final_path: &Path) -> io::Result<PathBuf> {
        let dir = final_path.parent().unwrap_or(Path::new("."));
        fs::create_dir_all(dir)?;
        let name = final_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!("{TEMP_PREFIX}{}-{n}-{name}", std::process::id()));
        self.files
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((tmp.clone(), final_path.to_path_buf()));
        Ok(tmp)
    }

    /// The final paths staged so far.
    pub fn finals(&self) -> Vec<PathBuf> {
        self.files
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .map(|(_, f)| f.clone())
            .collect()
    }

    /// Renames every staged file into place under the lock of `lock_dir`, after
    /// removing `stale` files (outputs of an earlier run that this one replaces;
    /// staged files and other runs' temporary files are never removed).
    ///
    /// Every staged file is checked to exist before anything is renamed, so the
    /// usual failures leave the previous outputs complete; on any error the
    /// remaining temporary files are removed.
    pub fn commit(mut self, lock_dir: &Path, stale: &[PathBuf]) -> io::Result<()> {
        fs::create_dir_all(lock_dir)?;
        let lock = File::create(lock_dir.join(".estlab.lock"))?;
        lock.lock()?;
        let files = self.files.lock().unwrap_or_else(|e| e.into_inner()).clone();
        for (tmp, _) in &files {
            if !tmp.is_file() {
                return Err(io::Error::new(
                    io::ErrorKind::NotFound,
                    format!("{} was not written", tmp.display()),
                ));
            }
        }
        // What would make a rename fail is found before any file is moved or
        // removed, so that a refused commit leaves every earlier output as it
        // was (a rename that fails for another reason midway cannot be undone).
        for (_, fin) in &files {
            if fin.is_dir() {
                return Err(io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    format!(
                        "{}: a folder is where this output goes; move it away",
                        fin.display()
                    ),
                ));
            }
        }
        for f in stale {
            let is_temp = f
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(TEMP_PREFIX));
            if !is_temp && !files.iter().any(|(_, fin)| fin == f) {
                let _ = fs::remove_file(f);
            }
        }
        for (tmp, fin) in &files {
            fs::rename(tmp, fin).map_err(|e| {
                io::Error::new(
                    e.kind(),
                    format!("{} → {}: {e}", tmp.display(), fin.display()),
                )
            })?;
        }
        self.committed = true;
        drop(lock);
        Ok(())
    }
}

impl Drop for Staging {
    /// Without a commit, nothing staged survives.
    fn drop(&mut self) {
        if !self.committed {
            for (tmp, _) in self.files.lock().unwrap_or_else(|e| e.into_inner()).iter() {
                // Already renamed into place, or never written: nothing to remove.
                let _ = fs::remove_file(tmp);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_files_vanish_and_committed_ones_replace() {
        let dir = std::env::temp_dir().join(format!("estlab-staging-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.txt");
        fs::write(&target, "old").unwrap();
        {
            let s = Staging::new();
            let tmp = s.stage(&target).unwrap();
            fs::write(&tmp, "half").unwrap();
        }
        assert_eq!(fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(
            fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file left"
        );
        let stale = dir.join("stale.rrd");
        fs::write(&stale, "x").unwrap();
        let s = Staging::new();
        fs::write(s.stage(&target).unwrap(), "new").unwrap();
        s.commit(&dir, std::slice::from_ref(&stale)).unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "new");
        assert!(!stale.exists());
        fs::remove_dir_all(&dir).unwrap();
    }
}
