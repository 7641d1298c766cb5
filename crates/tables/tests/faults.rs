//! Injected numerical faults: a deliberately broken estimator registered for the
//! test ends its runs as `diverged` with time and reason, and the tables count the
//! divergences and compute the other metrics over the completed runs only.

use estlab_estimators::{Estimator, EstimatorError, Innovation, Stage};
use estlab_sim::registry::{Boxed, BuildContext, Entry, Registry};
use estlab_sim::{Outcome, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;
use nalgebra::{Matrix2, SVector, Vector1, Vector2};

/// Fails its predict at step 100 (t = 2 s).
struct FailsAtStep100 {
    steps: u32,
    x: Vector2<f64>,
}

impl Estimator<2, 1> for FailsAtStep100 {
    fn name(&self) -> &str {
        "fails"
    }
    fn predict(&mut self, _u: f64) -> Result<(), EstimatorError> {
        self.steps += 1;
        if self.steps == 100 {
            Err(EstimatorError::NotPositiveDefinite {
                stage: Stage::Predict,
                what: "covariance",
            })
        } else {
            Ok(())
        }
    }
    fn update(&mut self, z: &SVector<f64, 1>) -> Result<Innovation<1>, EstimatorError> {
        self.x[0] = z[0];
        Ok(Innovation {
            nu: Vector1::new(0.0),
            s: nalgebra::Matrix1::new(1.0),
        })
    }
    fn state(&self) -> Vector2<f64> {
        self.x
    }
    fn covariance(&self) -> Matrix2<f64> {
        Matrix2::identity()
    }
    fn last_innovation(&self) -> Option<Innovation<1>> {
        None
    }
}

/// Reports an indefinite covariance without saying so (a buggy user estimator).
struct Indefinite(FailsAtStep100);

impl Estimator<2, 1> for Indefinite {
    fn name(&self) -> &str {
        "indefinite"
    }
    fn predict(&mut self, _u: f64) -> Result<(), EstimatorError> {
        Ok(())
    }
    fn update(&mut self, z: &SVector<f64, 1>) -> Result<Innovation<1>, EstimatorError> {
        self.0.update(z)
    }
    fn state(&self) -> Vector2<f64> {
        self.0.x
    }
    fn covariance(&self) -> Matrix2<f64> {
        Matrix2::new(1.0, 2.0, 2.0, 1.0)
    }
    fn last_innovation(&self) -> Option<Innovation<1>> {
        None
    }
}

fn build_fails(ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
    Ok(Box::new(FailsAtStep100 {
        steps: 0,
        x: ctx.prior.mean,
    }))
}

fn build_indefinite(ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
    Ok(Box::new(Indefinite(FailsAtStep100 {
        steps: 0,
        x: ctx.prior.mean,
    })))
}

const FILE: &str = r#"
description: fault injection
runs: 5
duration_s: 4.0
estimators: [ekf-analytic, fails, indefinite, ukf]
scenarios:
  - name: kick
    events:
      - kick: { t: 3.0, delta_omega: 2.2 }
"#;

#[test]
fn divergences_are_recorded_counted_and_left_out_of_the_means() {
    let registry = Registry::builtin()
        .with(Entry {
            name: "fails",
            summary: "test",
            accepts: &[],
            model_based: false,
            build: build_fails,
        })
        .with(Entry {
            name: "indefinite",
            summary: "test",
            accepts: &[],
            model_based: false,
            build: build_indefinite,
        });
    let exp = config::parse("faults", FILE, &registry).unwrap();
    let mut c = Collector::new(&exp);
    for run in 0..exp.runs {
        let out = simulate_run(&exp, run);
        for t in &out.traces {
            match exp.estimators[t.estimator].label.as_str() {
                "fails" => {
                    let Outcome::Diverged {
                        step,
                        t: time,
                        reason,
                    } = &t.outcome
                    else {
                        panic!("fails did not diverge")
                    };
                    assert_eq!(*step, 100);
                    assert!((time - 2.0).abs() < 1e-12);
                    assert!(
                        reason.contains("fails: predict: covariance is not positive definite"),
                        "{reason}"
                    );
                    assert_eq!(t.len(), 101, "rows 0..=100, the last one marked diverged");
                    assert_eq!(t.row_status(100), "diverged");
                    assert!(t.theta_hat[100].is_nan());
                }
                "indefinite" => {
                    let Outcome::Diverged { step, reason, .. } = &t.outcome else {
                        panic!("indefinite did not diverge")
                    };
                    assert_eq!(*step, 0);
                    assert!(reason.contains("non-finite estimate or NEES"), "{reason}");
                }
                _ => assert_eq!(t.outcome, Outcome::Completed),
            }
        }
        c.add(&exp, &out);
    }
    let t = summary::tables(&exp, &c);
    let row = |name: &str| t.summary.iter().find(|r| r.estimator == name).unwrap();
    assert_eq!((row("fails").diverged, row("fails").completed), (5, 0));
    assert_eq!(
        (row("indefinite").diverged, row("indefinite").completed),
        (5, 0)
    );
    assert!(
        row("fails").mean("rmse_omega").is_nan(),
        "no completed run: no mean"
    );
    assert!(row("fails").anees.is_nan());
    assert_eq!(
        (row("ekf-analytic").diverged, row("ekf-analytic").completed),
        (0, 5)
    );
    assert!(row("ekf-analytic").mean("rmse_omega").is_finite());
    // The frames carry the status and reason; the verdict names the divergences.
    let metrics = summary::metrics_frame(&exp, &c).unwrap();
    let status = metrics.column("status").unwrap().str().unwrap().clone();
    assert_eq!(status.iter().filter(|s| *s == Some("diverged")).count(), 10);
    let verdict = summary::verdict(&exp, &c, &t);
    assert!(
        verdict.contains("`fails` 5 of 5") && verdict.contains("`indefinite` 5 of 5"),
        "{verdict}"
    );
}
