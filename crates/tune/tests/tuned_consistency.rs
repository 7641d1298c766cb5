//! After NIS tuning the filter's ANIS lies in its band on the kick's quiet
//! window, after NEES tuning its ANEES does: tuned on 20 runs, checked in
//! closed loop on 100 fresh seeds (the configured q_scale 4 leaves ANEES at
//! 1.33, below its band [1.63, 2.41]).

use estlab_sim::{Experiment, Registry, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tune::{Objective, Problem, by_consistency};

/// This package's directory, from cargo at run time: a test binary reused from
/// a clone elsewhere (one target directory shared by clones, as `.ci/run` does)
/// has the other clone's `env!("CARGO_MANIFEST_DIR")` compiled in.
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), Into::into)
}

fn kick() -> Experiment {
    let path = manifest_dir().join("../../experiments/kick.yaml");
    let mut exp = config::load(&path, &Registry::builtin()).unwrap();
    exp.estimators.retain(|e| e.label == "ekf-analytic");
    exp
}

/// The quiet window's mean ANEES and ANIS over `runs` closed-loop runs from
/// `seed`, with their per-step bands.
fn quiet(exp: &Experiment, q_scale: f64, seed: u64, runs: u64) -> [(f64, f64, f64); 2] {
    let mut x = exp.clone();
    (x.seed, x.runs) = (seed, runs);
    x.estimators[0].q_scale = q_scale;
    let mut c = Collector::new(&x);
    for r in 0..runs {
        c.add(&x, &simulate_run(&x, r));
    }
    let cons = c.consistency(0, 0);
    let d = x.scenarios[0].disturbance_step().unwrap() as usize;
    let anees = cons.anees[..d].iter().sum::<f64>() / d as f64;
    let nis: Vec<f64> = cons.anis[..d].iter().flatten().copied().collect();
    let anis = nis.iter().sum::<f64>() / nis.len() as f64;
    let (nb, ib) = (cons.nees_band.unwrap(), cons.nis_band.unwrap());
    [(anees, nb.lo, nb.hi), (anis, ib.lo, ib.hi)]
}

fn tuned(objective: Objective) -> f64 {
    let mut exp = kick();
    exp.runs = 20;
    let data: Vec<_> = (0..exp.runs)
        .flat_map(|r| simulate_run(&exp, r).traces)
        .collect();
    let d = exp.scenarios[0].disturbance_step().unwrap() as usize;
    let p = Problem {
        exp: &exp,
        traces: data.iter().collect(),
        until: vec![d; data.len()],
        r_scale: 1.0,
        plot_points: 0,
    };
    let t = by_consistency(&p, objective, 2).unwrap();
    let f = &t.fits[0];
    assert!(f.identifiable(), "{f:?}");
    f.value
}

#[test]
fn nis_tuning_brings_anis_into_its_band_and_nees_tuning_anees() {
    let exp = kick();
    let [before_nees, _] = quiet(&exp, 4.0, 5000, 100);
    assert!(
        before_nees.0 < before_nees.1,
        "configured ANEES {before_nees:?}"
    );
    let q = tuned(Objective::Nis);
    let [_, anis] = quiet(&exp, q, 5000, 100);
    assert!(
        anis.0 >= anis.1 && anis.0 <= anis.2,
        "q_scale {q}: ANIS {anis:?}"
    );
    let q = tuned(Objective::Nees);
    let [anees, _] = quiet(&exp, q, 5000, 100);
    assert!(
        anees.0 >= anees.1 && anees.0 <= anees.2,
        "q_scale {q}: ANEES {anees:?}"
    );
}
