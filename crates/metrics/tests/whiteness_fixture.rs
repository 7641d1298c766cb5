//! Ljung–Box Q and p, the sample autocorrelation and the normalised
//! autocorrelation against an independent implementation: statsmodels'
//! `acorr_ljungbox` and `acf`, and numpy dot products, run once by
//! `tools/fixtures/ljung_box.py` into `data/fixtures/ljung_box.csv`. ≤ 1e-10.

use estlab_metrics::whiteness::{ljung_box, normalised_autocorrelation, sample_autocorrelation};

/// This package's directory, from cargo at run time: a test binary reused from
/// a clone elsewhere (one target directory shared by clones, as `.ci/run` does)
/// has the other clone's `env!("CARGO_MANIFEST_DIR")` compiled in.
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

fn fixture() -> (Vec<f64>, Vec<(String, usize, f64)>) {
    let path = manifest_dir().join("../../data/fixtures/ljung_box.csv");
    let text = std::fs::read_to_string(path).expect("the fixture is committed");
    let mut e = Vec::new();
    let mut rows = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (kind, lag, v) = (f[0], f[1].parse().unwrap(), f[2].parse::<f64>().unwrap());
        if kind == "e" {
            e.push(v);
        } else {
            rows.push((kind.to_string(), lag, v));
        }
    }
    (e, rows)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-10 * b.abs().max(1e-300) || (a - b).abs() <= 1e-15
}

#[test]
fn ljung_box_and_autocorrelations_equal_statsmodels_and_numpy() {
    let (e, rows) = fixture();
    assert_eq!(e.len(), 300);
    let acf = sample_autocorrelation(&e, 10);
    let rho = normalised_autocorrelation(&e, 10);
    let mut checked = 0;
    for (kind, lag, want) in rows {
        let got = match kind.as_str() {
            "q" => ljung_box(&e, lag).unwrap().q,
            "p" => ljung_box(&e, lag).unwrap().p,
            "acf" => acf[lag - 1],
            "rho" => rho[lag - 1],
            other => panic!("unknown row {other}"),
        };
        assert!(close(got, want), "{kind} at lag {lag}: {got} vs {want}");
        checked += 1;
    }
    assert_eq!(checked, 40);
}
