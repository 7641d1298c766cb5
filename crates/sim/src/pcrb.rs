//! The posterior Cramér–Rao bound (Tichavský, Muravchik & Nehorai 1998) along
//! a run's truth: the smallest mean squared error any estimator can reach on
//! the filters' model, with the truth's noise ([docs/consistency.md], "The
//! posterior Cramér–Rao bound").
//!
//! The information recursion of the paper, with the Jacobians taken at the
//! truth (as Stone Soup's PCRB metric does),
//!
//! ```text
//! J₀ = P₀⁻¹,   J_{k+1} = (Q + F_k·J_k⁻¹·F_kᵀ)⁻¹ + Σ_j h_jᵀ·h_j / σ_j²
//! ```
//!
//! (`F_k = ∂f/∂x` at the true `x_k` and the applied `u_k`, `h_j` row `j` of
//! `H = ∂h/∂x` at the true `x_{k+1}`, the sum over the readings that arrived
//! at `k + 1`), is run here in its covariance form `B_k = J_k⁻¹`:
//!
//! ```text
//! B⁻ = F_k·B_k·F_kᵀ + Q,   then for each reading j:  B ← B − B·h_jᵀ·h_j·B / (h_j·B·h_jᵀ + σ_j²)
//! ```
//!
//! (the update computed in Joseph's form, which keeps a reading far more
//! precise than `B` from cancelling to zero or below)
//!
//! which is the same matrix by the matrix inversion lemma, needs no inverse,
//! and stays defined when `Q = 0` makes `J` unbounded in the directions a
//! deterministic model contracts. The readings are independent (the truth
//! draws each sensor's noise apart), so they enter one at a time. Readings at
//! step 0 update `B₀ = P₀` as they update the filters' prior: `B_k` is then
//! comparable with the `P_{k|k}` the runner records at step `k`.
//!
//! What the bound assumes: the truth's noise is Gaussian with the sensor's
//! `σ` (an outlier mixture's heavier tail is not in it) and the filters'
//! model is the truth's. Where a scenario's truth differs from the model (a
//! mismatch, the pendulum's RK4 truth against its Euler model) it is the
//! bound of the model the filters believe, taken along the true path.
//!
//! [docs/consistency.md]: ../../../docs/consistency.md

use crate::config::Experiment;
use crate::plants::Plant;
use crate::runner::RunTrace;
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};

/// Runs the bound's recursion over `steps` steps and hands each step's
/// `B_k = J_k⁻¹` to `each`: `truth(k)` and `input(k)` are the true state and
/// the applied input at step `k`, `variance(k, j)` the variance of reading
/// `j` at step `k` if it arrived (`None`: no reading). A reading whose
/// innovation variance `h·B·hᵀ + σ²` is not positive (a perfect reading of
/// a state already known exactly) adds nothing.
#[allow(clippy::too_many_arguments)]
pub fn pcrb_path<Mo, const N: usize, const M: usize, const U: usize>(
    model: &Mo,
    q: &SMatrix<f64, N, N>,
    p0: &SMatrix<f64, N, N>,
    steps: usize,
    truth: impl Fn(usize) -> SVector<f64, N>,
    input: impl Fn(usize) -> SVector<f64, U>,
    variance: impl Fn(usize, usize) -> Option<f64>,
    mut each: impl FnMut(usize, &SMatrix<f64, N, N>),
) where
    Mo: Model<N, M, U> + ?Sized,
{
    let mut b = *p0;
    for k in 0..steps {
        if k > 0 {
            let f = model.transition_jacobian(&truth(k - 1), &input(k - 1));
            b = f * b * f.transpose() + q;
        }
        let mut h = None;
        for j in 0..M {
            let Some(r) = variance(k, j) else {
                continue;
            };
            let hk = *h.get_or_insert_with(|| model.measurement_jacobian(&truth(k)));
            let row = hk.row(j);
            let bh: SVector<f64, N> = b * row.transpose();
            let s = (row * bh)[0] + r;
            if s > 0.0 && s.is_finite() {
                // Joseph's form, in O(n²) for one reading: C = (I − k·h)·B,
                // then B ← C·(I − k·h)ᵀ + σ²·k·kᵀ. The same matrix as
                // B − B·hᵀ·h·B/s, but without its cancellation when σ² is
                // far below h·B·hᵀ (precision.yaml's 3e-10 rad against a
                // prior of 0.1 rad), where that form leaves 0 or less.
                let gain = bh / s;
                let c = b - gain * bh.transpose();
                let ch = c * row.transpose();
                b = c - ch * gain.transpose() + gain * gain.transpose() * r;
            }
        }
        b = (b + b.transpose()) * 0.5;
        each(k, &b);
    }
}

/// The bound's diagonal along a simulated trace's truth, one column per state
/// over the trace's first `steps` rows, for the experiment's plant: the
/// filters' model, the truth's `Q_true`, the scenario's prior covariance and
/// each reading's `σ²` at the step it arrived. `None` for a replayed log,
/// which has no truth.
pub fn bound_diagonal(exp: &Experiment, trace: &RunTrace, steps: usize) -> Option<Vec<Vec<f64>>> {
    if exp.scenarios[trace.scenario].log.is_some() {
        return None;
    }
    Some(with_plant!(&exp.plant, p => bound_on(exp, p, trace, steps)))
}

fn bound_on<P, const N: usize, const M: usize, const U: usize>(
    exp: &Experiment,
    plant: &P,
    trace: &RunTrace,
    steps: usize,
) -> Vec<Vec<f64>>
where
    P: Plant<N, M, U>,
{
    let sc = &exp.scenarios[trace.scenario];
    let steps = steps.min(trace.len());
    let mut out = vec![Vec::with_capacity(steps); N];
    pcrb_path::<_, N, M, U>(
        &plant.model(),
        &plant.q_true(),
        &SMatrix::<f64, N, N>::from_row_slice(&sc.prior.cov),
        steps,
        |k| SVector::from_fn(|i, _| trace.truth[i][k]),
        |k| SVector::from_fn(|i, _| trace.u[i][k]),
        |k, j| {
            trace.z[j][k]
                .is_some()
                .then(|| sc.sensor_at(j, k as u64).sigma.powi(2))
        },
        |_, b| {
            for (i, c) in out.iter_mut().enumerate() {
                c.push(b[(i, i)]);
            }
        },
    );
    out
}
