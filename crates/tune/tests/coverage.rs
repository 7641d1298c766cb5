//! Tuning against known noise: the pendulum's truth has q = 0.05 and σ_z =
//! 0.06, so the true q_scale and r_scale are 1 (the filters are configured at
//! q_scale 4, the seed's "conservative" choice, and that filter steers the
//! plant that made the data).

use estlab_sim::refilter::refilter;
use estlab_sim::{Experiment, Registry, RunTrace, config, simulate_run};
use estlab_tune::{Problem, by_likelihood};

fn nominal(runs: u64, seed: u64) -> Experiment {
    let text = format!(
        "description: known noise\nruns: {runs}\nseed: {seed}\nestimators: [ekf-analytic]\nscenarios:\n  - name: quiet\n"
    );
    config::parse("known", &text, &Registry::builtin()).unwrap_or_else(|p| panic!("{p:?}"))
}

/// Every run's trace of `data` scored over every step, R at the truth's.
fn problem<'a>(exp: &'a Experiment, data: &'a [RunTrace], plot_points: usize) -> Problem<'a> {
    Problem {
        exp,
        traces: data.iter().collect(),
        until: vec![usize::MAX; data.len()],
        r_scale: 1.0,
        plot_points,
    }
}

fn traces(exp: &Experiment) -> Vec<RunTrace> {
    (0..exp.runs)
        .flat_map(|r| simulate_run(exp, r).traces)
        .collect()
}

/// At the configured scales the open-loop pass is the closed-loop run: the
/// same NIS at every update, so the same sum.
#[test]
fn refiltering_at_the_configured_scales_reproduces_the_run() {
    let exp = nominal(3, 7);
    for t in traces(&exp) {
        let s = refilter(&exp, &t, 4.0, 1.0, usize::MAX).unwrap();
        let nis: f64 = t.nis.iter().flatten().sum();
        let updates = t.nis.iter().flatten().count();
        assert_eq!(s.updates, updates);
        assert!(
            (s.nis_sum - nis).abs() <= 1e-12 * nis,
            "{} vs {nis}",
            s.nis_sum
        );
    }
}

/// The equal-tailed `confidence` band of a count `X ~ Binomial(n, p)`: the
/// largest `lo` with `P(X < lo) ≤ α/2` and the smallest `hi` with
/// `P(X > hi) ≤ α/2`, α = 1 − confidence, so that a count outside `[lo, hi]`
/// has probability at most α when the true share is `p`. The pmf is summed in
/// logs (`(1 − p)^n` underflows for large `n`).
fn binomial_band(n: u64, p: f64, confidence: f64) -> (u64, u64) {
    let tail = (1.0 - confidence) / 2.0;
    let mut ln_pmf = n as f64 * (1.0 - p).ln();
    let mut pmf = Vec::with_capacity(n as usize + 1);
    for k in 0..=n {
        pmf.push(ln_pmf.exp());
        let k = k as f64;
        ln_pmf += (n as f64 - k).ln() - (k + 1.0).ln() + p.ln() - (1.0 - p).ln();
    }
    // P(X < k) for k = 0..=n+1, and P(X > k) = 1 − P(X < k + 1).
    let mut below = vec![0.0];
    for v in &pmf {
        below.push(below.last().unwrap() + v);
    }
    let total = *below.last().unwrap();
    let lo = (0..=n)
        .rev()
        .find(|&k| below[k as usize] / total <= tail)
        .unwrap_or(0);
    let hi = (0..=n)
        .find(|&k| 1.0 - below[k as usize + 1] / total <= tail)
        .unwrap_or(n);
    (lo, hi)
}

/// The band the coverage tests use, checked against values computed by hand
/// from Binomial(n, 0.95) (for n = 100: P(X ≤ 89) = 0.0115, P(X ≤ 90) = 0.0282,
/// P(X > 98) = 0.0371, P(X > 99) = 0.0059).
#[test]
fn the_binomial_band_is_the_equal_tailed_95_percent_band() {
    assert_eq!(binomial_band(100, 0.95, 0.95), (90, 99));
    // Binomial(20, 0.95): P(X ≤ 16) = 0.0159, P(X ≤ 17) = 0.0755; P(X > 19) = 0.358.
    assert_eq!(binomial_band(20, 0.95, 0.95), (17, 20));
    assert_eq!(binomial_band(1, 0.95, 0.95), (0, 1));
    // Large counts do not underflow: about 0.95·n ± 1.96·√(n·0.95·0.05).
    let (lo, hi) = binomial_band(10_000, 0.95, 0.95);
    assert!(
        (9452..=9458).contains(&lo) && (9542..=9548).contains(&hi),
        "{lo}..{hi}"
    );
}

/// Over 100 independent studies of 20 runs each, the profile-likelihood 95 %
/// interval for q_scale covers the true 1 in a share inside the equal-tailed
/// binomial 95 % band around 95 % for 100 studies, [90, 99]
/// ([`binomial_band`]).
#[test]
fn the_likelihood_interval_for_q_covers_the_truth_95_percent_of_the_time() {
    let (studies, runs) = (100u64, 20u64);
    let (lo, hi) = binomial_band(studies, 0.95, 0.95);
    let mut covered = 0;
    let mut estimates = Vec::new();
    for i in 0..studies {
        let exp = nominal(runs, 10_000 + i * runs);
        let data = traces(&exp);
        let p = problem(&exp, &data, 0);
        let t = by_likelihood(&p, false).unwrap();
        let f = &t.fits[0];
        estimates.push(f.value);
        if f.lo.is_some_and(|lo| lo <= 1.0) && f.hi.is_some_and(|hi| hi >= 1.0) {
            covered += 1;
        }
    }
    estimates.sort_by(f64::total_cmp);
    let median = estimates[estimates.len() / 2];
    println!("q_scale: covered in {covered} of {studies} studies, median estimate {median}");
    assert!(
        (lo..=hi).contains(&covered),
        "covered in {covered} of {studies} studies, outside the band [{lo}, {hi}] (median estimate {median})"
    );
    assert!((0.8..1.25).contains(&median), "median estimate {median}");
}

/// The same tuning on one and on two threads: the same bits.
#[test]
fn tuning_does_not_depend_on_the_thread_count() {
    let exp = nominal(8, 99);
    let data = traces(&exp);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let p = problem(&exp, &data, 41);
                by_likelihood(&p, false).unwrap()
            })
    };
    assert_eq!(run(1), run(2));
}

/// With `--params q,r`: both intervals (each parameter's profile likelihood,
/// the other maximised) cover the truth in a share inside the binomial 95 %
/// band for the number of studies (`ESTLAB_QR_STUDIES`, default 100, when
/// [90, 99]; with fewer studies the band is wider, e.g. [17, 20] for 20, but
/// it is asserted at every count).
#[test]
fn the_likelihood_intervals_for_q_and_r_cover_the_truth() {
    let studies: u64 = std::env::var("ESTLAB_QR_STUDIES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    assert!(studies > 0, "ESTLAB_QR_STUDIES=0: no study to check");
    let (lo, hi) = binomial_band(studies, 0.95, 0.95);
    let runs = 20u64;
    let mut covered = [0u64; 2];
    for i in 0..studies {
        let exp = nominal(runs, 50_000 + i * runs);
        let data = traces(&exp);
        let p = problem(&exp, &data, 0);
        let t = by_likelihood(&p, true).unwrap();
        for (k, f) in t.fits.iter().enumerate() {
            if f.lo.is_some_and(|lo| lo <= 1.0) && f.hi.is_some_and(|hi| hi >= 1.0) {
                covered[k] += 1;
            }
        }
    }
    println!("q_scale, r_scale: covered in {covered:?} of {studies} studies, band [{lo}, {hi}]");
    for c in covered {
        assert!(
            (lo..=hi).contains(&c),
            "covered in {covered:?} of {studies} studies, outside the band [{lo}, {hi}]"
        );
    }
}
