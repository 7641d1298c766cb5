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

/// Over 100 independent studies of 20 runs each, the profile-likelihood 95 %
/// interval for q_scale covers the true 1 in a share inside the binomial 95 %
/// band around 95 % for 100 studies, [90, 99] (Binomial(100, 0.95): its 2.5 %
/// and 97.5 % quantiles are 91 and 99; 90 is a study of slack).
#[test]
fn the_likelihood_interval_for_q_covers_the_truth_95_percent_of_the_time() {
    let (studies, runs) = (100u64, 20u64);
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
        (90..=99).contains(&covered),
        "covered in {covered} of {studies} studies (median estimate {median})"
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
/// the other maximised) cover the truth in a share inside the same band.
#[test]
fn the_likelihood_intervals_for_q_and_r_cover_the_truth() {
    let studies: u64 = std::env::var("ESTLAB_QR_STUDIES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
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
    println!("q_scale, r_scale: covered in {covered:?} of {studies} studies");
    if studies == 100 {
        for c in covered {
            assert!(
                (90..=99).contains(&c),
                "covered in {covered:?} of {studies}"
            );
        }
    }
}
