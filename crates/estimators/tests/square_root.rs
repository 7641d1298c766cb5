//! The square-root filters (`sr-ukf`, `sr-ckf`, `sr-ekf`) against the
//! full-covariance filters they factor, against the Kalman filter on the
//! linear-Gaussian models (with sensors missing at some steps), the typed error
//! of a rank-one downdate that would lose positive definiteness, and the sign
//! convention of the factor (lower triangular, positive diagonal).

mod common;
use common::{DT, SIGMA_Z, assert_close, prior, rng};
use estlab_estimators::{
    BuildContext, Ckf, Ekf, Estimator, EstimatorError, JacobianSource, ParamValue, RankOne, SrCkf,
    SrEkf, SrUkf, Stage, Ukf, UkfParams, builtin, cholesky_rank_one, lower_triangularise,
    lower_triangularise_led,
};
use estlab_model::{
    CartPole, Discretisation, Discretised, LinearModel, Model, Pendulum, PendulumParams, dlqr,
    white_accel_q,
};
use nalgebra::{
    Cholesky, Matrix1, Matrix2, Matrix3, RowVector2, SMatrix, SVector, Vector1, Vector2, Vector3,
};
use rand_distr::{Distribution, StandardNormal};

/// A square-root filter's factor, for the sign-convention checks.
trait Factored<const N: usize> {
    fn factor(&self) -> SMatrix<f64, N, N>;
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Factored<N> for SrUkf<Mdl, N, M, U> {
    fn factor(&self) -> SMatrix<f64, N, N> {
        SrUkf::factor(self)
    }
}
impl<Mdl, const N: usize, const M: usize, const U: usize> Factored<N> for SrCkf<Mdl, N, M, U> {
    fn factor(&self) -> SMatrix<f64, N, N> {
        SrCkf::factor(self)
    }
}
impl<Mdl, const N: usize, const M: usize, const U: usize> Factored<N> for SrEkf<Mdl, N, M, U> {
    fn factor(&self) -> SMatrix<f64, N, N> {
        SrEkf::factor(self)
    }
}

/// The factor is lower triangular (exact zeros above the diagonal) with a
/// positive diagonal, and the reported covariance is `S·Sᵀ`.
fn assert_lower_positive<const N: usize, const M: usize>(
    f: &(impl Factored<N> + Estimator<N, M>),
    what: &str,
) {
    let s = f.factor();
    for i in 0..N {
        assert!(s[(i, i)] > 0.0, "{what}: S[{i},{i}] = {}", s[(i, i)]);
        for j in i + 1..N {
            assert_eq!(s[(i, j)], 0.0, "{what}: S[{i},{j}] above the diagonal");
        }
    }
    assert_eq!(f.covariance(), s * s.transpose(), "{what}: P ≠ S·Sᵀ");
}

/// `a` and `b` agree to `tol` relative to their scale: each `x_i` to
/// `max(|x_i|, σ_i)`, each `P_ij` to `√(P_ii·P_jj)`.
fn assert_moments<const N: usize>(
    xa: &SVector<f64, N>,
    pa: &SMatrix<f64, N, N>,
    xb: &SVector<f64, N>,
    pb: &SMatrix<f64, N, N>,
    tol: f64,
    what: &str,
) {
    for i in 0..N {
        let scale = xb[i].abs().max(pb[(i, i)].sqrt());
        let err = (xa[i] - xb[i]).abs() / scale;
        assert!(
            err <= tol,
            "{what} x[{i}]: {} vs {} (relative {err:e} > {tol:e})",
            xa[i],
            xb[i]
        );
        for j in 0..N {
            let scale = (pb[(i, i)] * pb[(j, j)]).sqrt();
            let err = (pa[(i, j)] - pb[(i, j)]).abs() / scale;
            assert!(
                err <= tol,
                "{what} P[{i},{j}]: {} vs {} (relative {err:e} > {tol:e})",
                pa[(i, j)],
                pb[(i, j)]
            );
        }
    }
}

/// The pendulum seen by a camera at its tip: `z = [sin θ, cos θ]`, two
/// components, so that some steps can bring only one.
#[derive(Debug, Clone, Copy)]
struct TipCamera(Pendulum);

impl Model<2, 2> for TipCamera {
    fn dt(&self) -> f64 {
        self.0.dt()
    }
    fn transition(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
        self.0.transition(x, u)
    }
    fn transition_jacobian(&self, x: &Vector2<f64>, u: &Vector1<f64>) -> Matrix2<f64> {
        self.0.transition_jacobian(x, u)
    }
    fn measure(&self, x: &Vector2<f64>) -> SVector<f64, 2> {
        SVector::<f64, 2>::new(x[0].sin(), x[0].cos())
    }
    fn measurement_jacobian(&self, x: &Vector2<f64>) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(x[0].cos(), 0.0, -x[0].sin(), 0.0)
    }
}

/// Runs the square-root filter `a` and the full-covariance `b` on the same
/// closed-loop run of the pendulum, 500 steps of 20 ms with a 2.2 rad/s velocity
/// kick at step 300, readings every 5 steps; `mask(k)` says which components
/// arrive at step `k` (missing ones are NaN in `z`). Compares x, P (and ν, S at
/// each update) to `tol` relative and checks the factor's form at every step.
fn same_run<const M: usize, A: Factored<2> + Estimator<2, M>>(
    a: &mut A,
    b: &mut dyn Estimator<2, M>,
    h: impl Fn(&Vector2<f64>) -> SVector<f64, M>,
    mask: impl Fn(usize) -> [bool; M],
    tol: f64,
) {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let mut noise = rng(42);
    let mut x = Vector2::new(0.15, -0.2);
    let mut partial = 0;
    for k in 0..500 {
        let present = mask(k);
        if k % 5 == 0 && present.iter().any(|p| *p) {
            let mut z = h(&x)
                + SVector::<f64, M>::from_fn(|_, _| {
                    let v: f64 = StandardNormal.sample(&mut noise);
                    SIGMA_Z * v
                });
            for (zi, &here) in z.iter_mut().zip(&present) {
                if !here {
                    *zi = f64::NAN;
                }
            }
            partial += usize::from(!present.iter().all(|p| *p));
            let ia = a.update_masked(&z, &present).unwrap();
            let ib = b.update_masked(&z, &present).unwrap();
            let what = format!("{} vs {} step {k} update", a.name(), b.name());
            // ν to max(|ν|, √S), S to its own scale (as x and P).
            assert_moments(&ia.nu, &ia.s, &ib.nu, &ib.s, tol, &what);
            assert_eq!(ia.present, ib.present);
        }
        let what = format!("{} vs {} step {k}", a.name(), b.name());
        assert_moments(
            &a.state(),
            &a.covariance(),
            &b.state(),
            &b.covariance(),
            tol,
            &what,
        );
        assert_lower_positive(a, &what);
        let e = b.state();
        let u = Vector1::new((-30.0 * e[0] - 8.0 * e[1]).clamp(-15.0, 15.0));
        x = model.transition(&x, &u);
        if k == 300 {
            x[1] += 2.2;
        }
        a.predict(&u).unwrap();
        b.predict(&u).unwrap();
    }
    if M > 1 {
        assert!(partial > 10, "only {partial} partial updates");
    }
}

/// The agreement asked of a square-root filter and its full-covariance filter.
const TOL: f64 = 1e-10;

fn noise() -> (Matrix2<f64>, Matrix1<f64>) {
    (white_accel_q(0.2, DT), Matrix1::new(SIGMA_Z * SIGMA_Z))
}

/// Parameters with `W0c < 0` (α = 0.5, κ = 0: λ = −1.5, W0c = −0.25), so that
/// every SR-UKF step downdates by the zeroth sigma point.
const DOWNDATING: UkfParams = UkfParams {
    alpha: 0.5,
    beta: 2.0,
    kappa: Some(0.0),
};

#[test]
fn sr_ukf_equals_the_ukf_on_the_kick() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let (q, r) = noise();
    for params in [UkfParams::default(), DOWNDATING] {
        let w = estlab_estimators::SigmaWeights::new(2, &params).unwrap();
        let mut sr = SrUkf::new(model, params, q, r, x0, p0).unwrap();
        let mut full = Ukf::new(model, params, q, r, x0, p0).unwrap();
        assert_eq!(*sr.weights(), w);
        same_run(&mut sr, &mut full, |x| Vector1::new(x[0]), |_| [true], TOL);
    }
    assert!(
        estlab_estimators::SigmaWeights::new(2, &DOWNDATING)
            .unwrap()
            .cov0
            < 0.0
    );
}

#[test]
fn sr_ckf_equals_the_ckf_on_the_kick() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let (q, r) = noise();
    let mut sr = SrCkf::new(model, q, r, x0, p0).unwrap();
    let mut full = Ckf::new(model, q, r, x0, p0).unwrap();
    same_run(&mut sr, &mut full, |x| Vector1::new(x[0]), |_| [true], TOL);
}

#[test]
fn sr_ekf_equals_ekf_analytic_on_the_kick() {
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let (q, r) = noise();
    let mut sr = SrEkf::new(model, q, r, x0, p0).unwrap();
    let mut full = Ekf::new(
        "ekf-analytic",
        model,
        JacobianSource::Analytic,
        q,
        r,
        x0,
        p0,
    )
    .unwrap();
    same_run(&mut sr, &mut full, |x| Vector1::new(x[0]), |_| [true], TOL);
}

/// The tip camera's readings (used every 5 steps): both components every 10
/// steps, in between only `cos θ` (k ≡ 5 mod 20) or only `sin θ` (k ≡ 15).
fn camera_mask(k: usize) -> [bool; 2] {
    let both = k.is_multiple_of(10);
    [both || k % 20 == 15, both || k % 20 == 5]
}

#[test]
fn masked_updates_equal_the_full_filters_masked_updates() {
    let cam = TipCamera(Pendulum::new(PendulumParams::default(), DT));
    let (x0, p0) = prior();
    let q = white_accel_q(0.2, DT);
    // Correlated R, so that masking must really drop the missing row and column.
    let r = SMatrix::<f64, 2, 2>::new(1.0, 0.3, 0.3, 0.5) * SIGMA_Z * SIGMA_Z;
    let h = |x: &Vector2<f64>| SVector::<f64, 2>::new(x[0].sin(), x[0].cos());
    for params in [UkfParams::default(), DOWNDATING] {
        let mut sr = SrUkf::new(cam, params, q, r, x0, p0).unwrap();
        let mut full = Ukf::new(cam, params, q, r, x0, p0).unwrap();
        same_run(&mut sr, &mut full, h, camera_mask, TOL);
    }
    let mut sr = SrCkf::new(cam, q, r, x0, p0).unwrap();
    let mut full = Ckf::new(cam, q, r, x0, p0).unwrap();
    same_run(&mut sr, &mut full, h, camera_mask, TOL);
    let mut sr = SrEkf::new(cam, q, r, x0, p0).unwrap();
    let mut full = Ekf::new("ekf-analytic", cam, JacobianSource::Analytic, q, r, x0, p0).unwrap();
    same_run(&mut sr, &mut full, h, camera_mask, TOL);
}

/// A plain linear Kalman filter, written out with the textbook covariance
/// update (as in `linear_equivalence.rs`).
struct PlainKf {
    a: Matrix2<f64>,
    b: Vector2<f64>,
    c: RowVector2<f64>,
    q: Matrix2<f64>,
    r: f64,
    x: Vector2<f64>,
    p: Matrix2<f64>,
}

impl PlainKf {
    fn predict(&mut self, u: f64) {
        self.x = self.a * self.x + self.b * u;
        self.p = self.a * self.p * self.a.transpose() + self.q;
    }
    fn update(&mut self, z: f64) -> (f64, f64) {
        let s = (self.c * self.p * self.c.transpose())[0] + self.r;
        let k = self.p * self.c.transpose() / s;
        let nu = z - (self.c * self.x)[0];
        self.x += k * nu;
        self.p = (Matrix2::identity() - k * self.c) * self.p;
        (nu, s)
    }
}

fn sr_filters<Mdl: Model<N, M> + Clone + 'static, const N: usize, const M: usize>(
    model: Mdl,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
    x0: SVector<f64, N>,
    p0: SMatrix<f64, N, N>,
) -> Vec<Box<dyn Estimator<N, M>>> {
    vec![
        Box::new(SrUkf::new(model.clone(), UkfParams::default(), q, r, x0, p0).unwrap()),
        Box::new(SrUkf::new(model.clone(), DOWNDATING, q, r, x0, p0).unwrap()),
        Box::new(SrCkf::new(model.clone(), q, r, x0, p0).unwrap()),
        Box::new(SrEkf::new(model, q, r, x0, p0).unwrap()),
    ]
}

#[test]
fn square_root_filters_equal_the_linear_kalman_filter_over_500_steps() {
    let model = LinearModel::small_angle_pendulum(&PendulumParams::default(), DT);
    let (q, r) = noise();
    let (x0, p0) = prior();
    let mut kf = PlainKf {
        a: model.a,
        b: model.b,
        c: model.c,
        q,
        r: r[(0, 0)],
        x: x0,
        p: p0,
    };
    let mut filters = sr_filters(model, q, r, x0, p0);
    let mut rng = rng(7);
    let mut truth = Vector2::new(0.15, -0.2);
    for k in 0..500 {
        if k % 5 == 0 {
            let noise: f64 = StandardNormal.sample(&mut rng);
            let z = truth[0] + SIGMA_Z * noise;
            let (nu, s) = kf.update(z);
            for f in filters.iter_mut() {
                let innov = f.update(&Vector1::new(z)).unwrap();
                let what = format!("{} step {k}", f.name());
                assert_close(&[innov.nu[0]], &[nu], 1e-12, &format!("{what} ν"));
                assert_close(&[innov.s[(0, 0)]], &[s], 1e-12, &format!("{what} S"));
                let nis = innov.nis().unwrap();
                assert_close(&[nis], &[nu * nu / s], 1e-12, &format!("{what} NIS"));
            }
        }
        for f in &filters {
            let what = format!("{} step {k}", f.name());
            assert_close(f.state().as_slice(), kf.x.as_slice(), 1e-12, &what);
            assert_close(f.covariance().as_slice(), kf.p.as_slice(), 1e-12, &what);
        }
        let u = (-30.0 * kf.x[0] - 8.0 * kf.x[1]).clamp(-15.0, 15.0);
        truth = model.transition(&truth, &Vector1::new(u));
        kf.predict(u);
        for f in filters.iter_mut() {
            f.predict(&Vector1::new(u)).unwrap();
        }
    }
}

#[test]
fn square_root_filters_equal_the_kalman_filter_on_the_cart_pole_with_sensors_missing() {
    // The linearised cart-pole (4 states; position and angle sensors at
    // different rates), as `cart_pole_linear.rs` builds it.
    let cp = Discretised::new(CartPole::default(), DT, Discretisation::Euler, [0, 2]);
    let zero = SVector::<f64, 4>::zeros();
    let u0 = Vector1::new(0.0);
    let a = cp.transition_jacobian(&zero, &u0);
    let b = cp.transition(&zero, &Vector1::new(1.0)) - cp.transition(&zero, &u0);
    let c = cp.measurement_jacobian(&zero);
    let model: LinearModel<4, 2> = LinearModel { a, b, c, dt: DT };
    let weights = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([10.0, 1.0, 100.0, 1.0]));
    let k_lqr = dlqr(&a, &b, &weights, 1.0).unwrap();
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1e-6, 1e-3, 1e-6, 1e-3]));
    let sig = [0.005, 0.06];
    let r = SMatrix::<f64, 2, 2>::new(sig[0] * sig[0], 0.0, 0.0, sig[1] * sig[1]);
    let x0 = SVector::<f64, 4>::new(0.0, 0.0, 0.05, 0.0);
    let p0 = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1e-4, 1e-2, 2.5e-3, 4e-2]));
    let (mut x, mut p) = (x0, p0);
    let mut filters = sr_filters(model, q, r, x0, p0);
    let mut rng = rng(21);
    let mut truth = SVector::<f64, 4>::new(0.01, 0.0, 0.08, -0.1);
    let mut partial = 0;
    for k in 0..500 {
        let pos = k % 5 == 0;
        let ang = k % 10 == 0 || k % 10 == 7;
        if pos || ang {
            let n0: f64 = StandardNormal.sample(&mut rng);
            let n1: f64 = StandardNormal.sample(&mut rng);
            let z = [
                pos.then(|| truth[0] + sig[0] * n0),
                ang.then(|| truth[2] + sig[1] * n1),
            ];
            // The Kalman filter over the rows that arrived, one at a time
            // (R is diagonal, so sequential scalar updates are the joint one).
            for (row, zi) in z.iter().enumerate() {
                if let Some(zi) = zi {
                    let ci = c.row(row).into_owned();
                    let s = (ci * p * ci.transpose())[0] + r[(row, row)];
                    let gain = p * ci.transpose() / s;
                    x += gain * (zi - (ci * x)[0]);
                    p = (SMatrix::<f64, 4, 4>::identity() - gain * ci) * p;
                }
            }
            let zv = SVector::<f64, 2>::new(z[0].unwrap_or(f64::NAN), z[1].unwrap_or(f64::NAN));
            for f in filters.iter_mut() {
                let innov = f.update_masked(&zv, &[pos, ang]).unwrap();
                assert_eq!(innov.dof(), usize::from(pos) + usize::from(ang));
                assert!(innov.nis().unwrap().is_finite());
            }
            partial += usize::from(!(pos && ang));
        }
        for f in &filters {
            let what = format!("{} step {k}", f.name());
            assert_close(f.state().as_slice(), x.as_slice(), 1e-12, &what);
            assert_close(f.covariance().as_slice(), p.as_slice(), 1e-12, &what);
        }
        let u = Vector1::new((-(k_lqr * x)[0]).clamp(-20.0, 20.0));
        truth = model.transition(&truth, &u);
        x = a * x + b * u[0];
        p = a * p * a.transpose() + q;
        for f in filters.iter_mut() {
            f.predict(&u).unwrap();
        }
    }
    assert!(partial > 50, "{partial} partial updates");
}

#[test]
fn a_downdate_that_would_lose_positive_definiteness_is_a_typed_error() {
    let l = Matrix2::new(1.0, 0.0, 0.0, 2.0);
    let not_pd = |e: Result<(), EstimatorError>| {
        e == Err(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "test downdate",
        })
    };
    // L·Lᵀ − v·vᵀ with v = (1.5, 0): the first pivot 1 − 2.25 < 0.
    // v = (1, 0): exactly singular. v = (0.5, 3): the second pivot fails
    // (4 − 9 − …), after the first succeeded.
    for v in [
        Vector2::new(1.5, 0.0),
        Vector2::new(1.0, 0.0),
        Vector2::new(0.5, 3.0),
        Vector2::new(0.0, -2.5),
    ] {
        let mut s = l;
        let r = cholesky_rank_one(
            &mut s,
            &v,
            RankOne::Downdate,
            Stage::Update,
            "test downdate",
        );
        assert!(not_pd(r.clone()), "{v}: {r:?}");
        assert!(s.iter().all(|e| e.is_finite()), "{v}: a NaN in {s}");
    }
    // A non-finite vector is NonFinite, not a NaN factor.
    let mut s = l;
    let r = cholesky_rank_one(
        &mut s,
        &Vector2::new(f64::NAN, 0.0),
        RankOne::Update,
        Stage::Predict,
        "v",
    );
    assert_eq!(
        r,
        Err(EstimatorError::NonFinite {
            stage: Stage::Predict,
            what: "v"
        })
    );
    // A downdate that keeps it positive definite is the Cholesky factor of the difference.
    let l3 = Matrix3::new(2.0, 0.0, 0.0, 0.5, 1.5, 0.0, -0.3, 0.2, 1.0);
    let v = Vector3::new(0.9, -0.6, 0.4);
    let want = l3 * l3.transpose() - v * v.transpose();
    let mut s = l3;
    cholesky_rank_one(&mut s, &v, RankOne::Downdate, Stage::Update, "t").unwrap();
    assert!((s - Cholesky::new(want).unwrap().unpack()).abs().max() < 1e-14);
    let mut s = l3;
    cholesky_rank_one(&mut s, &v, RankOne::Update, Stage::Update, "t").unwrap();
    let want = l3 * l3.transpose() + v * v.transpose();
    assert!((s - Cholesky::new(want).unwrap().unpack()).abs().max() < 1e-14);
}

/// `x ↦ x²`, measured directly: with `n = 1`, α = 1, β = 0, κ = −½ the sigma
/// points of `(0, 1)` are `0, ±√½` and `W0c = −1`, `Wi = 1`: the propagated
/// points are `0, ½, ½` with mean 1, so `P⁻ = −1·1 + 2·¼ = −½ < 0`.
#[derive(Debug, Clone, Copy)]
struct Square;

impl Model<1, 1> for Square {
    fn dt(&self) -> f64 {
        1.0
    }
    fn transition(&self, x: &Vector1<f64>, _: &Vector1<f64>) -> Vector1<f64> {
        Vector1::new(x[0] * x[0])
    }
    fn transition_jacobian(&self, x: &Vector1<f64>, _: &Vector1<f64>) -> Matrix1<f64> {
        Matrix1::new(2.0 * x[0])
    }
    fn measure(&self, x: &Vector1<f64>) -> Vector1<f64> {
        *x
    }
    fn measurement_jacobian(&self, _: &Vector1<f64>) -> Matrix1<f64> {
        Matrix1::new(1.0)
    }
}

#[test]
fn an_indefinite_sr_ukf_prediction_is_a_typed_error_not_a_nan() {
    let params = UkfParams {
        alpha: 1.0,
        beta: 0.0,
        kappa: Some(-0.5),
    };
    let (q, r, x0, p0) = (
        Matrix1::new(0.0),
        Matrix1::new(0.1),
        Vector1::new(0.0),
        Matrix1::new(1.0),
    );
    let mut sr = SrUkf::new(Square, params, q, r, x0, p0).unwrap();
    let mut full = Ukf::new(Square, params, q, r, x0, p0).unwrap();
    let u = Vector1::new(0.0);
    match sr.predict(&u) {
        Err(EstimatorError::NotPositiveDefinite {
            stage: Stage::Predict,
            what,
        }) => assert!(what.contains("zeroth sigma point"), "{what}"),
        other => panic!("expected NotPositiveDefinite, got {other:?}"),
    }
    // The full UKF fails too (its P⁻ = −½), and the SR-UKF kept its last
    // (finite) estimate.
    assert!(matches!(
        full.predict(&u),
        Err(EstimatorError::NotPositiveDefinite { .. })
    ));
    assert_eq!(sr.covariance(), p0);
    assert_eq!(sr.state(), x0);
}

#[test]
fn triangularisation_is_the_cholesky_factor_of_a_at_with_a_non_negative_diagonal() {
    let mut noise = rng(3);
    for (rows, cols) in [(1, 1), (2, 6), (3, 3), (4, 9), (5, 12)] {
        let mut a: Vec<f64> = (0..rows * cols)
            .map(|_| StandardNormal.sample(&mut noise))
            .collect();
        // A negative leading entry that is alone in its row: only a sign flip.
        if cols > 1 {
            a[..cols].fill(0.0);
            a[0] = -0.7;
        }
        let aat = |m: &[f64], i: usize, j: usize| -> f64 {
            (0..cols).map(|k| m[i * cols + k] * m[j * cols + k]).sum()
        };
        let before: Vec<f64> = (0..rows * rows)
            .map(|ij| aat(&a, ij / rows, ij % rows))
            .collect();
        let mut l = a.clone();
        lower_triangularise(&mut l, rows, cols);
        for i in 0..rows {
            assert!(l[i * cols + i] >= 0.0, "{rows}×{cols}: L[{i},{i}] < 0");
            for j in i + 1..cols {
                assert_eq!(l[i * cols + j], 0.0, "{rows}×{cols}: L[{i},{j}]");
            }
            for j in 0..rows {
                let err = (aat(&l, i, j) - before[i * rows + j]).abs();
                assert!(err < 1e-12, "{rows}×{cols}: (L·Lᵀ)[{i},{j}] off by {err:e}");
            }
        }
    }
}

#[test]
fn the_three_are_registered_with_the_ukf_parameters_for_sr_ukf() {
    let reg = builtin::<Pendulum, 2, 1, 1>();
    for name in ["sr-ukf", "sr-ckf", "sr-ekf"] {
        assert!(reg.get(name).is_some(), "{name} not registered");
    }
    let model = Pendulum::new(PendulumParams::default(), DT);
    let (x0, p0) = prior();
    let (q, r) = noise();
    let ctx = BuildContext {
        model: &model,
        q,
        r,
        prior_mean: x0,
        prior_cov: p0,
        rate_pairs: &[],
        direct: &[],
        seed: 1,
        label: "sr",
    };
    let entry = reg.get("sr-ukf").unwrap();
    let given = [
        ("alpha".to_string(), ParamValue::Number(0.5)),
        ("kappa".to_string(), ParamValue::Number(0.0)),
    ];
    let params = entry.parse(&given, 2).unwrap();
    let mut built = entry.build(&params, &ctx).unwrap();
    let mut direct = SrUkf::new(model, DOWNDATING, q, r, x0, p0).unwrap();
    built.update(&Vector1::new(0.12)).unwrap();
    direct.update(&Vector1::new(0.12)).unwrap();
    assert_eq!(built.covariance(), direct.covariance());
    assert_eq!(built.name(), "sr-ukf");
    let bad = [("kappa".to_string(), ParamValue::Number(-2.5))];
    assert!(entry.parse(&bad, 2).is_err());
    let unknown = [("scheme".to_string(), ParamValue::Text("x".into()))];
    assert!(reg.get("sr-ekf").unwrap().parse(&unknown, 2).is_err());
    for name in ["sr-ckf", "sr-ekf"] {
        let e = reg.get(name).unwrap();
        let est = e.build(&e.parse(&[], 2).unwrap(), &ctx).unwrap();
        assert_eq!(est.name(), name);
    }
}

/// The update's pre-array `[[√R, B], [0, S]]` (√R lower triangular, m × m)
/// triangularised with its `m` leading rows skipped where they are zero
/// (`lower_triangularise_led`, what `sr-ekf`'s update runs) is the generic
/// triangularisation's result, entry for entry, for m = 1…6 and n = 1…5,
/// from a lower-triangular √R and from a diagonal one, and with every entry
/// scaled by 1e-150 or 1e150, which takes the rows through the rescaling
/// (their σ outside the safe range).
#[test]
fn the_led_triangularisation_is_the_generic_one() {
    let mut rng = rng(11);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    for m in 1..=6 {
        for n in 1..=5 {
            for (diagonal, scale) in [(false, 1.0), (true, 1.0), (false, 1e-150), (true, 1e150)] {
                let k = m + n;
                let mut a = vec![0.0; k * k];
                for r in 0..m {
                    for c in 0..=r {
                        if c == r || !diagonal {
                            a[r * k + c] = if c == r {
                                0.1 + normal().abs()
                            } else {
                                normal()
                            };
                        }
                    }
                    for c in m..k {
                        a[r * k + c] = normal();
                    }
                }
                for r in 0..n {
                    for c in 0..=r {
                        a[(m + r) * k + m + c] = if c == r {
                            0.1 + normal().abs()
                        } else {
                            normal()
                        };
                    }
                }
                for v in a.iter_mut() {
                    *v *= scale;
                }
                let (mut generic, mut led) = (a.clone(), a);
                lower_triangularise(&mut generic, k, k);
                lower_triangularise_led(&mut led, k, k, m);
                assert!(generic.iter().all(|v| v.is_finite()));
                assert_eq!(
                    generic, led,
                    "m = {m}, n = {n}, diagonal √R: {diagonal}, scale {scale:e}"
                );
            }
        }
    }
}

/// What `sr-ekf`'s predict relies on with `Q = 0`: `[F·S, 0]` (n × 2n)
/// triangularises to the factor `[F·S]` (n × n) alone does, entry for entry.
#[test]
fn a_zero_block_adds_nothing_to_a_triangularisation() {
    let mut rng = rng(12);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    for n in 1..=7 {
        let a: Vec<f64> = (0..n * n).map(|_| normal()).collect();
        let mut padded = vec![0.0; n * 2 * n];
        for r in 0..n {
            padded[r * 2 * n..r * 2 * n + n].copy_from_slice(&a[r * n..(r + 1) * n]);
        }
        let mut alone = a;
        lower_triangularise(&mut alone, n, n);
        lower_triangularise(&mut padded, n, 2 * n);
        for r in 0..n {
            assert_eq!(
                alone[r * n..(r + 1) * n],
                padded[r * 2 * n..r * 2 * n + n],
                "n = {n}, row {r}"
            );
            assert!(
                padded[r * 2 * n + n..(r + 1) * 2 * n]
                    .iter()
                    .all(|v| *v == 0.0)
            );
        }
    }
}
