//! `--shard I/N` and `--shard auto`: which slice of the runs this process does.
//!
//! Shard `I` of `N` runs the runs `(I−1)·R/N .. I·R/N` of `R`; every run is
//! seeded by its own index (`seed + run`), never by the worker, so any split
//! gives the same runs. `auto` reads the index from the engine that started the
//! process:
//!
//! | engine | index | count |
//! |---|---|---|
//! | Slurm job array | `SLURM_ARRAY_TASK_ID` | `ESTLAB_SHARDS`, else `SLURM_ARRAY_TASK_COUNT` (or `MAX − MIN + 1`) |
//! | Kubernetes Indexed Job | `JOB_COMPLETION_INDEX` + 1 (it counts from 0) | `ESTLAB_SHARDS` |
//!
//! With `ESTLAB_SHARDS` set (the scripts of `estlab plan` set it), a Slurm task
//! id *is* the shard number, so `sbatch --array=2,4` re-runs exactly shards 2
//! and 4 of N. Without it the array must be contiguous and its task ids are
//! mapped from `MIN` on.

/// A `--shard` value as given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardArg {
    /// `I/N`.
    Fixed(u64, u64),
    /// `auto`: from the environment.
    Auto,
}

/// Parses `I/N` or `auto`.
pub fn parse_shard(s: &str) -> Result<ShardArg, String> {
    if s.trim() == "auto" {
        return Ok(ShardArg::Auto);
    }
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}` is not I/N (e.g. 1/4) or `auto`"))?;
    let (i, n) = (whole(i)?, whole(n)?);
    check(i, n)?;
    Ok(ShardArg::Fixed(i, n))
}

fn whole(s: &str) -> Result<u64, String> {
    s.trim()
        .parse()
        .map_err(|_| format!("`{}` is not a whole number", s.trim()))
}

fn check(i: u64, n: u64) -> Result<(), String> {
    if n == 0 || i == 0 || i > n {
        return Err(format!("shard {i}/{n}: need 1 ≤ I ≤ N"));
    }
    Ok(())
}

/// `(I, N)` from the environment (`var` looks a variable up), or what is
/// missing or wrong.
pub fn from_env(var: &dyn Fn(&str) -> Option<String>) -> Result<(u64, u64), String> {
    let num = |name: &str| -> Result<Option<u64>, String> {
        var(name)
            .map(|v| {
                v.trim()
                    .parse::<u64>()
                    .map_err(|_| format!("{name}={v:?} is not a whole number"))
            })
            .transpose()
    };
    let shards = num("ESTLAB_SHARDS")?;
    if shards == Some(0) {
        return Err("ESTLAB_SHARDS=0: at least 1 shard is required".into());
    }
    if let Some(task) = num("SLURM_ARRAY_TASK_ID")? {
        let (i, n) = match shards {
            Some(n) => (task, n),
            None => {
                let (min, max, count) = (
                    num("SLURM_ARRAY_TASK_MIN")?,
                    num("SLURM_ARRAY_TASK_MAX")?,
                    num("SLURM_ARRAY_TASK_COUNT")?,
                );
                let min = min.ok_or(
                    "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_MIN is not; set ESTLAB_SHARDS=N",
                )?;
                let n = match (count, max) {
                    (Some(c), _) => c,
                    (None, Some(max)) if max >= min => max - min + 1,
                    _ => {
                        return Err(
                            "SLURM_ARRAY_TASK_COUNT (or _MAX) is missing: set ESTLAB_SHARDS=N"
                                .into(),
                        );
                    }
                };
                if task < min {
                    return Err(format!(
                        "SLURM_ARRAY_TASK_ID={task} is below SLURM_ARRAY_TASK_MIN={min}"
                    ));
                }
                (task - min + 1, n)
            }
        };
        return check(i, n)
            .map(|()| (i, n))
            .map_err(|e| format!("Slurm: {e} (SLURM_ARRAY_TASK_ID={task})"));
    }
    if let Some(index) = num("JOB_COMPLETION_INDEX")? {
        let n = shards.ok_or(
            "JOB_COMPLETION_INDEX is set but ESTLAB_SHARDS is not: set it to the Job's completions",
        )?;
        let i = index + 1;
        return check(i, n).map(|()| (i, n)).map_err(|e| {
            format!("Kubernetes: {e} (JOB_COMPLETION_INDEX={index}, counting from 0)")
        });
    }
    Err("neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set; give --shard I/N".into())
}

/// Resolves a `--shard` value against the process environment.
pub fn resolve(arg: ShardArg) -> Result<(u64, u64), String> {
    match arg {
        ShardArg::Fixed(i, n) => Ok((i, n)),
        ShardArg::Auto => from_env(&|k| std::env::var(k).ok()),
    }
}

/// The runs of shard `i` of `n` out of `runs`.
pub fn range(runs: u64, i: u64, n: u64) -> std::ops::Range<u64> {
    (i - 1) * runs / n..i * runs / n
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> Result<(u64, u64), String> {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        from_env(&|k| m.get(k).cloned())
    }

    #[test]
    fn fixed_and_auto_parse() {
        assert_eq!(parse_shard("2/4"), Ok(ShardArg::Fixed(2, 4)));
        assert_eq!(parse_shard("auto"), Ok(ShardArg::Auto));
        assert!(parse_shard("0/4").unwrap_err().contains("1 ≤ I ≤ N"));
        assert!(parse_shard("5/4").unwrap_err().contains("1 ≤ I ≤ N"));
        assert!(
            parse_shard("a/4")
                .unwrap_err()
                .contains("not a whole number")
        );
        assert!(parse_shard("3").unwrap_err().contains("I/N"));
    }

    #[test]
    fn slurm_with_the_plans_shard_count_takes_the_task_id_as_the_shard() {
        // `sbatch --array=2,4` of a 4-shard plan: ids 2 and 4, count 2.
        let e = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_MAX", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
            ("ESTLAB_SHARDS", "4"),
        ];
        assert_eq!(env(&e), Ok((4, 4)));
    }

    #[test]
    fn slurm_without_a_shard_count_maps_from_min() {
        let e = [
            ("SLURM_ARRAY_TASK_ID", "10"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert_eq!(env(&e), Ok((1, 3)));
        let e = [
            ("SLURM_ARRAY_TASK_ID", "12"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_MAX", "12"),
        ];
        assert_eq!(env(&e), Ok((3, 3)));
    }

    #[test]
    fn slurm_bad_values_are_errors() {
        let index_past_count = [("SLURM_ARRAY_TASK_ID", "5"), ("ESTLAB_SHARDS", "4")];
        assert!(env(&index_past_count).unwrap_err().contains("1 ≤ I ≤ N"));
        let zero = [("SLURM_ARRAY_TASK_ID", "0"), ("ESTLAB_SHARDS", "4")];
        assert!(env(&zero).unwrap_err().contains("1 ≤ I ≤ N"));
        let word = [("SLURM_ARRAY_TASK_ID", "two"), ("ESTLAB_SHARDS", "4")];
        assert!(env(&word).unwrap_err().contains("not a whole number"));
        let no_count = [("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_MIN", "1")];
        assert!(env(&no_count).unwrap_err().contains("ESTLAB_SHARDS"));
        let below = [
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ];
        assert!(env(&below).unwrap_err().contains("below"));
        let zero_shards = [("SLURM_ARRAY_TASK_ID", "1"), ("ESTLAB_SHARDS", "0")];
        assert!(env(&zero_shards).unwrap_err().contains("ESTLAB_SHARDS=0"));
    }

    #[test]
    fn kubernetes_counts_from_zero_and_needs_the_count() {
        let e = [("JOB_COMPLETION_INDEX", "0"), ("ESTLAB_SHARDS", "4")];
        assert_eq!(env(&e), Ok((1, 4)));
        let e = [("JOB_COMPLETION_INDEX", "3"), ("ESTLAB_SHARDS", "4")];
        assert_eq!(env(&e), Ok((4, 4)));
        let past = [("JOB_COMPLETION_INDEX", "4"), ("ESTLAB_SHARDS", "4")];
        assert!(env(&past).unwrap_err().contains("Kubernetes"));
        let no_count = [("JOB_COMPLETION_INDEX", "1")];
        assert!(env(&no_count).unwrap_err().contains("ESTLAB_SHARDS"));
        let word = [("JOB_COMPLETION_INDEX", "-1"), ("ESTLAB_SHARDS", "4")];
        assert!(env(&word).unwrap_err().contains("not a whole number"));
    }

    #[test]
    fn elsewhere_auto_is_a_clear_error() {
        assert!(env(&[]).unwrap_err().contains("give --shard I/N"));
    }

    #[test]
    fn shards_partition_the_runs() {
        for (runs, n) in [(100, 4), (7, 3), (3, 5)] {
            let mut next = 0;
            for i in 1..=n {
                let r = range(runs, i, n);
                assert_eq!(r.start, next);
                next = r.end;
            }
            assert_eq!(next, runs);
        }
    }
}
