//! Injected numerical faults: a deliberately broken estimator registered for the
//! test ends its runs as `diverged` with time and reason, and the tables count the
//! divergences and compute the other metrics over the completed runs only.

use estlab_estimators::registry::Boxed;
use estlab_estimators::{
    BuildContext, Estimator, EstimatorDef, EstimatorError, Innovation, ParamError, ParamReader,
    Stage,
};
use estlab_model::Model;
use estlab_sim::registry::Registry;
use estlab_sim::{Cause, Outcome, config, simulate_run};
use estlab_tables::collect::Collector;
use estlab_tables::summary;
use nalgebra::{SMatrix, SVector};

/// Fails its predict at step 100 (t = 2 s).
struct FailsAtStep100<const N: usize> {
    steps: u32,
    x: SVector<f64, N>,
}

impl<const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for FailsAtStep100<N> {
    fn name(&self) -> &str {
        "fails"
    }
    fn predict(&mut self, _u: &SVector<f64, U>) -> Result<(), EstimatorError> {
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
    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        // Follows the first reading, so that the loop it closes stays up.
        if present[0] {
            self.x[0] = z[0];
        }
        Ok(Innovation {
            nu: SVector::zeros(),
            s: SMatrix::identity(),
            present: *present,
        })
    }
    fn state(&self) -> SVector<f64, N> {
        self.x
    }
    fn covariance(&self) -> SMatrix<f64, N, N> {
        SMatrix::identity()
    }
    fn last_innovation(&self) -> Option<Innovation<M>> {
        None
    }
}

/// Reports an indefinite covariance without saying so (a buggy user estimator).
struct Indefinite<const N: usize>(FailsAtStep100<N>);

impl<const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for Indefinite<N> {
    fn name(&self) -> &str {
        "indefinite"
    }
    fn predict(&mut self, _u: &SVector<f64, U>) -> Result<(), EstimatorError> {
        Ok(())
    }
    fn update_masked(
        &mut self,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, EstimatorError> {
        <FailsAtStep100<N> as Estimator<N, M, U>>::update_masked(&mut self.0, z, present)
    }
    fn state(&self) -> SVector<f64, N> {
        self.0.x
    }
    fn covariance(&self) -> SMatrix<f64, N, N> {
        // Off-diagonal entries larger than the diagonal: not positive definite.
        SMatrix::from_fn(|i, j| if i == j { 1.0 } else { 2.0 })
    }
    fn last_innovation(&self) -> Option<Innovation<M>> {
        None
    }
}

/// The registry entries of the two broken estimators: the whole of what a new
/// estimator needs besides its `Estimator` impl.
struct FailsDef;
impl EstimatorDef for FailsDef {
    const NAME: &'static str = "fails";
    const SUMMARY: &'static str = "test: fails at step 100";
    const PARAMS: &'static [&'static str] = &[];
    const MODEL_BASED: bool = false;
    type Params = ();
    fn parse(_: &mut ParamReader<'_>, _: usize) -> Result<(), ParamError> {
        Ok(())
    }
    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        _: &(),
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(FailsAtStep100 {
            steps: 0,
            x: ctx.prior_mean,
        }))
    }
}

struct IndefiniteDef;
impl EstimatorDef for IndefiniteDef {
    const NAME: &'static str = "indefinite";
    const SUMMARY: &'static str = "test: indefinite covariance";
    const PARAMS: &'static [&'static str] = &[];
    const MODEL_BASED: bool = false;
    type Params = ();
    fn parse(_: &mut ParamReader<'_>, _: usize) -> Result<(), ParamError> {
        Ok(())
    }
    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        _: &(),
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static,
    {
        Ok(Box::new(Indefinite(FailsAtStep100 {
            steps: 0,
            x: ctx.prior_mean,
        })))
    }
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
        .with::<FailsDef>()
        .with::<IndefiniteDef>();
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
                        cause,
                        reason,
                    } = &t.outcome
                    else {
                        panic!("fails did not diverge")
                    };
                    assert_eq!(*cause, Cause::Estimator);
                    assert_eq!(Cause::from_logged(reason), Cause::Estimator);
                    assert_eq!(*step, 100);
                    assert!((time - 2.0).abs() < 1e-12);
                    assert!(
                        reason.contains("fails: predict: covariance is not positive definite"),
                        "{reason}"
                    );
                    assert_eq!(t.len(), 101, "rows 0..=100, the last one marked diverged");
                    assert_eq!(t.row_status(100), "diverged");
                    assert!(t.estimate[0][100].is_nan());
                }
                "indefinite" => {
                    let Outcome::Diverged {
                        step,
                        reason,
                        cause,
                        ..
                    } = &t.outcome
                    else {
                        panic!("indefinite did not diverge")
                    };
                    assert_eq!(*cause, Cause::Estimator);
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
