//! The interacting multiple model filter (`imm`): with one mode, and with
//! identical modes, it is its filter; a short linear case computed here
//! independently fixes the mixing, the probability update and the combination;
//! bad parameters are refused with the field they concern; no step allocates.
// A counting global allocator needs `unsafe` (GlobalAlloc); it only forwards
// to the system allocator.
#![allow(unsafe_code)]

mod common;
use common::{DT, SIGMA_Z, assert_close, prior, rng};
use estlab_estimators::{
    BuildContext, Ekf, Estimator, Imm, ImmFilter, ImmMode, ImmParams, JacobianSource, ParamError,
    ParamValue, Ukf, UkfParams, builtin, stationary_distribution,
};
use estlab_model::{LinearModel, Model, Pendulum, PendulumParams, white_accel_q};
use nalgebra::{Matrix1, Matrix2, SMatrix, SVector, Vector1, Vector2};
use rand_distr::{Distribution, StandardNormal};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The pendulum seen by a camera at its tip: z = [sin θ, cos θ], two readings,
/// so that updates with one of them missing can be tried.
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

fn pendulum() -> Pendulum {
    Pendulum::new(PendulumParams::default(), DT)
}

fn filter_for<Mdl: Model<2, M> + Clone + 'static, const M: usize>(
    filter: ImmFilter,
    model: Mdl,
    q: Matrix2<f64>,
    r: SMatrix<f64, M, M>,
) -> Box<dyn Estimator<2, M>> {
    let (x0, p0) = prior();
    match filter {
        ImmFilter::EkfAnalytic => Box::new(
            Ekf::new(
                "ekf-analytic",
                model,
                JacobianSource::Analytic,
                q,
                r,
                x0,
                p0,
            )
            .unwrap(),
        ),
        ImmFilter::Ukf => Box::new(Ukf::new(model, UkfParams::default(), q, r, x0, p0).unwrap()),
    }
}

fn imm_for<Mdl: Model<2, M> + Clone + 'static, const M: usize>(
    params: &ImmParams,
    model: Mdl,
    q: Matrix2<f64>,
    r: SMatrix<f64, M, M>,
) -> Imm<Mdl, 2, M> {
    let (x0, p0) = prior();
    Imm::new(model, params, q, r, x0, p0).unwrap()
}

/// Runs `imm` and `reference` on the same closed-loop kicked pendulum run
/// (readings every 5th step; with two readings, every other reading has one
/// of them missing) and compares x̂, P, ν and S at every step to `tol`
/// (relative). `probabilities` checks the IMM's mode probabilities after every
/// update and predict.
fn same_run<const M: usize>(
    imm: &mut Imm<impl Model<2, M>, 2, M>,
    reference: &mut dyn Estimator<2, M>,
    h: impl Fn(&Vector2<f64>) -> SVector<f64, M>,
    tol: f64,
    probabilities: impl Fn(&[f64], &str),
) {
    let model = pendulum();
    let mut noise = rng(42);
    let mut x = Vector2::new(0.15, -0.2);
    for k in 0..400_usize {
        let what = format!("{} step {k}", reference.name());
        if k.is_multiple_of(5) {
            let z = h(&x)
                + SVector::<f64, M>::from_fn(|_, _| {
                    let v: f64 = StandardNormal.sample(&mut noise);
                    SIGMA_Z * v
                });
            let mut present = [true; M];
            if M > 1 && k % 10 == 5 {
                present[(k / 10) % M] = false;
            }
            let a = imm.update_masked(&z, &present).unwrap();
            let b = reference.update_masked(&z, &present).unwrap();
            assert_close(a.nu.as_slice(), b.nu.as_slice(), tol, &format!("{what} ν"));
            assert_close(a.s.as_slice(), b.s.as_slice(), tol, &format!("{what} S"));
            assert_eq!(a.present, present);
            assert_eq!(imm.last_innovation(), Some(a));
            probabilities(imm.mode_probabilities(), &format!("{what} after update"));
        }
        assert_close(
            imm.state().as_slice(),
            reference.state().as_slice(),
            tol,
            &format!("{what} x"),
        );
        assert_close(
            imm.covariance().as_slice(),
            reference.covariance().as_slice(),
            tol,
            &format!("{what} P"),
        );
        let e = imm.state();
        let u = Vector1::new((-30.0 * e[0] - 8.0 * e[1]).clamp(-15.0, 15.0));
        x = model.transition(&x, &u);
        if k == 300 {
            x[1] += 2.2;
        }
        imm.predict(&u).unwrap();
        reference.predict(&u).unwrap();
        assert_eq!(imm.last_innovation(), None);
        probabilities(imm.mode_probabilities(), &format!("{what} after predict"));
    }
}

const FILTERS: [ImmFilter; 2] = [ImmFilter::EkfAnalytic, ImmFilter::Ukf];

#[test]
fn one_mode_is_its_filter() {
    let q = white_accel_q(0.2, DT) * 4.0;
    for filter in FILTERS {
        let params = ImmParams::new(filter, vec![ImmMode::q(1.0)], vec![vec![1.0]], None).unwrap();
        assert_eq!(params.initial, vec![1.0]);
        let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
        let mut imm = imm_for(&params, pendulum(), q, r);
        let mut reference = filter_for(filter, pendulum(), q, r);
        same_run(
            &mut imm,
            reference.as_mut(),
            |x| Vector1::new(x[0]),
            1e-12,
            |mu, what| assert_eq!(mu, &[1.0], "{what}"),
        );
        // Two readings, some updates with one of them missing.
        let camera = TipCamera(pendulum());
        let r2 = Matrix2::identity() * (SIGMA_Z * SIGMA_Z);
        let mut imm = imm_for(&params, camera, q, r2);
        let mut reference = filter_for(filter, camera, q, r2);
        same_run(
            &mut imm,
            reference.as_mut(),
            |x| camera.measure(x),
            1e-12,
            |mu, what| assert_eq!(mu, &[1.0], "{what}"),
        );
    }
}

#[test]
fn two_modes_in_closed_form_are_the_general_loops() {
    // Two modes take a path of their own: the mixtures in closed form
    // (wa·Pa + wb·Pb + wa·wb·D·Dᵀ) and the posterior probabilities from the
    // log-odds. The same two beside a third that nothing can reach
    // (probability 0 at every step) take the general loops (the sums over modes
    // of `docs/estimators.md`, the likelihoods normalised in the log domain),
    // whose terms for the third are all +0. The two IMMs must agree in x̂, P, ν,
    // S and the probabilities over a kicked closed-loop run, to 1e-14: they
    // differ in the last bits (by less than 2e-15 here).
    let q = white_accel_q(0.2, DT) * 4.0;
    let camera = TipCamera(pendulum());
    for filter in FILTERS {
        let modes = vec![ImmMode::q(0.5), ImmMode::q(100.0)];
        let two = ImmParams::new(
            filter,
            modes.clone(),
            vec![vec![0.9985, 0.0015], vec![0.1, 0.9]],
            None,
        )
        .unwrap();
        let three = ImmParams::new(
            filter,
            [modes, vec![ImmMode::q(7.0)]].concat(),
            vec![
                vec![0.9985, 0.0015, 0.0],
                vec![0.1, 0.9, 0.0],
                vec![0.5, 0.5, 0.0],
            ],
            Some(vec![two.initial[0], two.initial[1], 0.0]),
        )
        .unwrap();
        let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
        let (mut a, mut b) = (
            imm_for(&two, pendulum(), q, r),
            imm_for(&three, pendulum(), q, r),
        );
        same_run(&mut a, &mut b, |x| Vector1::new(x[0]), 1e-14, |_, _| {});
        let (pa, pb) = (a.mode_probabilities(), b.mode_probabilities());
        assert_close(pa, &pb[..2], 1e-14, "μ");
        assert_eq!(pb[2], 0.0);
        // The kick moved the probabilities: both paths followed the second mode.
        assert!(pa[1] > 1e-6, "μ = {pa:?}");
        // Two readings, some updates with one of them missing.
        let r2 = Matrix2::identity() * (SIGMA_Z * SIGMA_Z);
        let (mut a, mut b) = (imm_for(&two, camera, q, r2), imm_for(&three, camera, q, r2));
        same_run(&mut a, &mut b, |x| camera.measure(x), 1e-14, |_, _| {});
        assert_close(
            a.mode_probabilities(),
            &b.mode_probabilities()[..2],
            1e-14,
            "μ",
        );
    }
}

#[test]
fn identical_modes_are_the_filter_and_keep_the_stationary_probabilities() {
    let q = white_accel_q(0.2, DT) * 4.0;
    // π = Πᵀπ: π₁·0.1 = π₂·0.3, so π = (0.75, 0.25).
    let transition = vec![vec![0.9, 0.1], vec![0.3, 0.7]];
    let stationary = [0.75, 0.25];
    for filter in FILTERS {
        let params = ImmParams::new(
            filter,
            vec![ImmMode::q(1.0), ImmMode::q(1.0)],
            transition.clone(),
            None,
        )
        .unwrap();
        assert_close(&params.initial, &stationary, 1e-15, "default initial");
        let check = |mu: &[f64], what: &str| assert_close(mu, &stationary, 1e-12, what);
        let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
        let mut imm = imm_for(&params, pendulum(), q, r);
        let mut reference = filter_for(filter, pendulum(), q, r);
        same_run(
            &mut imm,
            reference.as_mut(),
            |x| Vector1::new(x[0]),
            1e-12,
            check,
        );
        let camera = TipCamera(pendulum());
        let r2 = Matrix2::identity() * (SIGMA_Z * SIGMA_Z);
        let mut imm = imm_for(&params, camera, q, r2);
        let mut reference = filter_for(filter, camera, q, r2);
        same_run(
            &mut imm,
            reference.as_mut(),
            |x| camera.measure(x),
            1e-12,
            check,
        );
    }
    // Three identical modes, a 3 × 3 chain.
    let t3 = vec![
        vec![0.8, 0.15, 0.05],
        vec![0.2, 0.7, 0.1],
        vec![0.1, 0.3, 0.6],
    ];
    let pi = stationary_distribution(&t3).unwrap();
    for j in 0..3 {
        let next: f64 = (0..3).map(|i| t3[i][j] * pi[i]).sum();
        assert!((next - pi[j]).abs() < 1e-15, "Πᵀπ = π at {j}");
    }
    assert!((pi.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    let params = ImmParams::new(
        ImmFilter::EkfAnalytic,
        vec![ImmMode::q(1.0); 3],
        t3.clone(),
        None,
    )
    .unwrap();
    assert_eq!(params.initial, pi);
    let r = Matrix1::new(SIGMA_Z * SIGMA_Z);
    let mut imm = imm_for(&params, pendulum(), q, r);
    let mut reference = filter_for(ImmFilter::EkfAnalytic, pendulum(), q, r);
    same_run(
        &mut imm,
        reference.as_mut(),
        |x| Vector1::new(x[0]),
        1e-12,
        |mu, what| assert_close(mu, &pi, 1e-12, what),
    );
    // No unique stationary distribution (two absorbing modes): uniform.
    let absorbing = vec![vec![1.0, 0.0], vec![0.0, 1.0]];
    assert_eq!(stationary_distribution(&absorbing), None);
    let params = ImmParams::new(
        ImmFilter::EkfAnalytic,
        vec![ImmMode::q(1.0), ImmMode::q(2.0)],
        absorbing,
        None,
    )
    .unwrap();
    assert_eq!(params.initial, vec![0.5, 0.5]);
}

/// One mode of the hand computation: a textbook Kalman filter.
#[derive(Debug, Clone, Copy)]
struct Kf {
    x: Vector2<f64>,
    p: Matrix2<f64>,
    q: Matrix2<f64>,
    r: f64,
}

#[test]
#[allow(clippy::needless_range_loop)] // j and i index the modes, as in the maths
fn a_hand_computed_linear_case_fixes_mixing_and_combination() {
    let model = LinearModel::small_angle_pendulum(&PendulumParams::default(), DT);
    let (a, b, c) = (model.a, model.b, model.c);
    let q = white_accel_q(0.2, DT);
    let r = SIGMA_Z * SIGMA_Z;
    let (x0, p0) = prior();
    // Two modes that differ in Q and R, so that their estimates, their
    // likelihoods and the spread terms all differ.
    let (q_scales, r_scales) = ([1.0, 400.0], [1.0, 3.0]);
    let t = [[0.95, 0.05], [0.2, 0.8]];
    let mu0 = [0.6, 0.4];
    let params = ImmParams::new(
        ImmFilter::EkfAnalytic,
        (0..2)
            .map(|j| ImmMode {
                q_scale: q_scales[j],
                r_scale: r_scales[j],
            })
            .collect(),
        t.iter().map(|row| row.to_vec()).collect(),
        Some(mu0.to_vec()),
    )
    .unwrap();
    let mut imm = Imm::<_, 2, 1>::new(model, &params, q, Matrix1::new(r), x0, p0).unwrap();

    let mut kf = [0, 1].map(|j| Kf {
        x: x0,
        p: p0,
        q: q * q_scales[j],
        r: r * r_scales[j],
    });
    let mut mu = mu0;
    let combine = |kf: &[Kf; 2], mu: &[f64; 2]| {
        let x = kf[0].x * mu[0] + kf[1].x * mu[1];
        let mut p = Matrix2::zeros();
        for j in 0..2 {
            let d = kf[j].x - x;
            p += mu[j] * (kf[j].p + d * d.transpose());
        }
        (x, p)
    };
    let check = |imm: &Imm<_, 2, 1>, kf: &[Kf; 2], mu: &[f64; 2], what: &str| {
        let (x, p) = combine(kf, mu);
        assert_close(
            imm.state().as_slice(),
            x.as_slice(),
            1e-12,
            &format!("{what} x"),
        );
        assert_close(
            imm.covariance().as_slice(),
            p.as_slice(),
            1e-12,
            &format!("{what} P"),
        );
        assert_close(imm.mode_probabilities(), mu, 1e-12, &format!("{what} μ"));
        for j in 0..2 {
            let (xj, pj) = imm.mode_estimate(j);
            assert_close(
                xj.as_slice(),
                kf[j].x.as_slice(),
                1e-12,
                &format!("{what} x{j}"),
            );
            assert_close(
                pj.as_slice(),
                kf[j].p.as_slice(),
                1e-12,
                &format!("{what} P{j}"),
            );
        }
    };
    let readings = [0.13, 0.21, 0.05];
    let inputs = [1.5, -4.0, 0.5];
    let mut spread_share: f64 = 0.0;
    for (step, (&z, &u)) in readings.iter().zip(&inputs).enumerate() {
        // Mode-matched updates, likelihoods N(ν; 0, S), the mixture's innovation.
        let mut nu = [0.0; 2];
        let mut s = [0.0; 2];
        let mut like = [0.0; 2];
        for j in 0..2 {
            let m = &mut kf[j];
            s[j] = (c * m.p * c.transpose())[0] + m.r;
            nu[j] = z - (c * m.x)[0];
            let k = m.p * c.transpose() / s[j];
            m.x += k * nu[j];
            m.p = (Matrix2::identity() - k * c) * m.p;
            like[j] =
                (-0.5 * nu[j] * nu[j] / s[j]).exp() / (2.0 * std::f64::consts::PI * s[j]).sqrt();
        }
        let nu_mix = mu[0] * nu[0] + mu[1] * nu[1];
        let s_mix: f64 = (0..2)
            .map(|j| mu[j] * (s[j] + (nu[j] - nu_mix).powi(2)))
            .sum();
        let total = like[0] * mu[0] + like[1] * mu[1];
        mu = [like[0] * mu[0] / total, like[1] * mu[1] / total];
        let innovation = imm.update(&Vector1::new(z)).unwrap();
        assert_close(
            &[innovation.nu[0]],
            &[nu_mix],
            1e-12,
            &format!("step {step} ν"),
        );
        assert_close(
            &[innovation.s[(0, 0)]],
            &[s_mix],
            1e-12,
            &format!("step {step} S"),
        );
        check(&imm, &kf, &mu, &format!("step {step} update"));
        assert!((mu[0] - mu0[0]).abs() > 1e-3, "the likelihoods move μ");

        // Mixing: c̄_j = Σ_i π_ij μ_i, μ_{i|j} = π_ij μ_i / c̄_j.
        let c_bar = [0, 1].map(|j| t[0][j] * mu[0] + t[1][j] * mu[1]);
        let mut mixed = kf;
        for j in 0..2 {
            let w = [0, 1].map(|i| t[i][j] * mu[i] / c_bar[j]);
            let x_mix = kf[0].x * w[0] + kf[1].x * w[1];
            let mut p_mix = Matrix2::zeros();
            let mut spread = Matrix2::zeros();
            for i in 0..2 {
                let d = kf[i].x - x_mix;
                p_mix += w[i] * kf[i].p;
                spread += w[i] * d * d.transpose();
            }
            spread_share = spread_share.max(spread.norm() / p_mix.norm());
            mixed[j].x = x_mix;
            mixed[j].p = p_mix + spread;
        }
        // Mode-matched predictions from the mixed starts.
        kf = mixed;
        for m in &mut kf {
            m.x = a * m.x + b * u;
            m.p = a * m.p * a.transpose() + m.q;
        }
        mu = c_bar;
        imm.predict(&Vector1::new(u)).unwrap();
        check(&imm, &kf, &mu, &format!("step {step} predict"));
    }
    // The spread-of-means terms are far above the tolerance: the test sees them.
    assert!(spread_share > 1e-6, "spread share {spread_share:e}");
}

/// Parses `given` as the experiment loader hands it over (through the registry
/// entry, so unknown parameters are refused first).
fn parse(given: &[(&str, ParamValue)]) -> Result<ImmParams, ParamError> {
    let registry = builtin::<Pendulum, 2, 1, 1>();
    let entry = registry.get("imm").expect("imm is registered");
    let given: Vec<(String, ParamValue)> = given
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    entry
        .parse(&given, 2)
        .map(|p| p.get::<ImmParams>().unwrap().clone())
}

/// A parameter written as (flow) YAML, structured as the experiment loader
/// hands it over: lists and string-keyed maps as `ParamValue::List` and `Map`
/// (the loader's own conversion is `param_value` in estlab-sim's validate.rs).
fn yaml(s: &str) -> ParamValue {
    fn conv(v: &serde_yaml::Value) -> ParamValue {
        use serde_yaml::Value;
        match v {
            Value::Number(n) => ParamValue::Number(n.as_f64().unwrap()),
            Value::String(s) => ParamValue::Text(s.clone()),
            Value::Bool(b) => ParamValue::Bool(*b),
            Value::Sequence(items) => ParamValue::List(items.iter().map(conv).collect()),
            Value::Mapping(m) => ParamValue::Map(
                m.iter()
                    .map(|(k, v)| (k.as_str().unwrap().to_string(), conv(v)))
                    .collect(),
            ),
            other => ParamValue::Other(format!("{other:?}")),
        }
    }
    conv(&serde_yaml::from_str(s).unwrap_or_else(|e| panic!("{s}: {e}")))
}

fn text(s: &str) -> ParamValue {
    ParamValue::Text(s.to_string())
}

#[track_caller]
fn refused(given: &[(&str, ParamValue)], field: &str, message: &str) {
    match parse(given) {
        Ok(p) => panic!("{given:?} accepted: {p:?}"),
        Err(e) => {
            assert_eq!(e.field, field, "{e}");
            assert!(e.message.contains(message), "{e}: no `{message}`");
        }
    }
}

#[test]
fn parameters_are_read_and_bad_ones_refused() {
    // Defaults (calibrated on the kick, docs/estimators.md): q_scale 0.5 and
    // 100, [[0.9985, 0.0015], [0.1, 0.9]], its stationary π.
    let d = parse(&[]).unwrap();
    assert_eq!(d, ImmParams::default());
    assert_eq!(d.filter, ImmFilter::EkfAnalytic);
    assert_eq!(d.modes, vec![ImmMode::q(0.5), ImmMode::q(100.0)]);
    assert_eq!(d.transition, vec![vec![0.9985, 0.0015], vec![0.1, 0.9]]);
    assert_close(
        &d.initial,
        &[0.1 / 0.1015, 0.0015 / 0.1015],
        1e-14,
        "default π",
    );

    // The contract's example, as the loader passes it.
    let p = parse(&[
        ("modes", yaml("[ { q_scale: 1 }, { q_scale: 100 } ]")),
        ("transition", yaml("[[0.98, 0.02], [0.10, 0.90]]")),
        ("filter", text("ekf-analytic")),
    ])
    .unwrap();
    assert_eq!(p.modes, vec![ImmMode::q(1.0), ImmMode::q(100.0)]);
    assert_eq!(p.transition, vec![vec![0.98, 0.02], vec![0.1, 0.9]]);
    assert_close(&p.initial, &[0.1 / 0.12, 0.02 / 0.12], 1e-15, "π");

    // Flow YAML, r_scale, ukf, initial.
    let p = parse(&[
        (
            "modes",
            yaml("[{ q_scale: 1 }, { q_scale: 2.5e2, r_scale: 4 }]"),
        ),
        ("transition", yaml("[[0.9, 0.1], [0.5, 0.5]]")),
        ("filter", text("ukf")),
        ("initial", yaml("[0.25, 0.75]")),
    ])
    .unwrap();
    assert_eq!(p.filter, ImmFilter::Ukf);
    assert_eq!(
        p.modes,
        vec![
            ImmMode::q(1.0),
            ImmMode {
                q_scale: 250.0,
                r_scale: 4.0
            }
        ]
    );
    assert_eq!(p.initial, vec![0.25, 0.75]);

    // One mode needs no transition matrix.
    let p = parse(&[("modes", yaml("[{ q_scale: 3 }]"))]).unwrap();
    assert_eq!(p.transition, vec![vec![1.0]]);

    let two = ("modes", yaml("[{ q_scale: 1 }, { q_scale: 100 }]"));
    refused(
        &[
            two.clone(),
            ("transition", yaml("[[0.98, 0.03], [0.1, 0.9]]")),
        ],
        "transition[0]",
        "sums to",
    );
    refused(
        &[
            two.clone(),
            ("transition", yaml("[[0.98, 0.02], [0.1, 0.9000001]]")),
        ],
        "transition[1]",
        "sums to",
    );
    refused(
        &[
            two.clone(),
            ("transition", yaml("[[1.1, -0.1], [0.1, 0.9]]")),
        ],
        "transition[0][1]",
        "≥ 0",
    );
    refused(
        &[two.clone(), ("transition", yaml("[[1.0]]"))],
        "transition",
        "has 1 rows but there are 2 modes",
    );
    refused(
        &[
            two.clone(),
            ("transition", yaml("[[0.5, 0.5], [0.2, 0.3, 0.5]]")),
        ],
        "transition[1]",
        "has 3 entries",
    );
    refused(
        &[two.clone(), ("transition", yaml("[[0.5, 0.5], 7]"))],
        "transition[1]",
        "not a list",
    );
    refused(
        &[two.clone(), ("transition", yaml("[[0.5, x], [0.5, 0.5]]"))],
        "transition[0][1]",
        "not a number",
    );
    refused(&[("modes", yaml("[]"))], "modes", "at least one mode");
    refused(
        &[("modes", yaml("[{ q_scale: 1 }, { q_scale: 0 }]"))],
        "modes[1].q_scale",
        "> 0",
    );
    refused(
        &[(
            "modes",
            yaml("[{ q_scale: 1, r_scale: -1 }, { q_scale: 2 }]"),
        )],
        "modes[0].r_scale",
        "> 0",
    );
    refused(
        &[("modes", yaml("[{ q: 1 }, { q_scale: 2 }]"))],
        "modes[0].q",
        "q_scale, r_scale",
    );
    refused(&[("modes", yaml("[1, 400]"))], "modes[0]", "not a mode");
    refused(&[("modes", ParamValue::Number(2.0))], "modes", "not a list");
    refused(
        &[(
            "modes",
            yaml("[{ q_scale: 1 }, { q_scale: 2 }, { q_scale: 3 }]"),
        )],
        "transition",
        "required with 3 modes",
    );
    refused(&[("filter", text("pf"))], "filter", "ekf-analytic or ukf");
    refused(&[("initial", yaml("[0.5, 0.6]"))], "initial", "sums to");
    refused(&[("initial", yaml("[1.0]"))], "initial", "has 1 entries");
    refused(&[("initial", yaml("[1.5, -0.5]"))], "initial[1]", "≥ 0");
    refused(
        &[("transition", text("[[0.9, 0.1], [0.5, 0.5]]"))],
        "transition",
        "is not a matrix",
    );
    refused(
        &[("modes", ParamValue::Other("null (no value)".into()))],
        "modes",
        "not allowed",
    );
    refused(&[("mode", yaml("[]"))], "mode", "takes no `mode`");
}

#[test]
fn the_registry_builds_it_and_reports_mode_probabilities() {
    let registry = builtin::<Pendulum, 2, 1, 1>();
    let (x0, p0) = prior();
    let ctx = BuildContext {
        model: &pendulum(),
        q: white_accel_q(0.2, DT) * 4.0,
        r: Matrix1::new(SIGMA_Z * SIGMA_Z),
        prior_mean: x0,
        prior_cov: p0,
        rate_pairs: &[],
        direct: &[],
        seed: 1,
        label: "imm",
    };
    let imm_entry = registry.get("imm").unwrap();
    let params = imm_entry.parse(&[], 2).unwrap();
    let mut imm = imm_entry.build(&params, &ctx).unwrap();
    assert_eq!(imm.name(), "imm");
    let ekf_entry = registry.get("ekf-analytic").unwrap();
    let ekf = ekf_entry
        .build(&ekf_entry.parse(&[], 2).unwrap(), &ctx)
        .unwrap();
    assert_eq!(ekf.mode_probabilities(), None);
    let start = imm.mode_probabilities().unwrap().to_vec();
    assert_close(&start, &ImmParams::default().initial, 0.0, "start");
    imm.update(&Vector1::new(0.1)).unwrap();
    imm.predict(&Vector1::new(0.0)).unwrap();
    imm.update(&Vector1::new(0.3)).unwrap();
    let mu = imm.mode_probabilities().unwrap();
    assert!((mu.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert_ne!(mu, start.as_slice());
}

// A thread-local counting allocator: only the counting thread's allocations
// count, so the other tests of this binary may run beside it.
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNTING.try_with(|on| {
            if on.get() {
                let _ = COUNT.try_with(|n| n.set(n.get() + 1));
            }
        });
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steps_do_not_allocate() {
    let camera = TipCamera(pendulum());
    let q = white_accel_q(0.2, DT) * 4.0;
    let r = Matrix2::identity() * (SIGMA_Z * SIGMA_Z);
    for filter in FILTERS {
        let params = ImmParams::new(
            filter,
            vec![ImmMode::q(1.0), ImmMode::q(400.0), ImmMode::q(20.0)],
            vec![
                vec![0.98, 0.01, 0.01],
                vec![0.1, 0.8, 0.1],
                vec![0.2, 0.2, 0.6],
            ],
            None,
        )
        .unwrap();
        let mut imm = imm_for(&params, camera, q, r);
        let z = SVector::<f64, 2>::new(0.1, 0.99);
        imm.update(&z).unwrap();
        imm.predict(&Vector1::new(0.1)).unwrap();
        COUNT.with(|n| n.set(0));
        COUNTING.with(|on| on.set(true));
        for k in 0..200 {
            match k % 3 {
                0 => imm.update(&z).map(|_| ()).unwrap(),
                1 => imm.update_masked(&z, &[false, true]).map(|_| ()).unwrap(),
                _ => {}
            }
            imm.predict(&Vector1::new(0.1)).unwrap();
        }
        COUNTING.with(|on| on.set(false));
        let n = COUNT.with(Cell::get);
        assert_eq!(n, 0, "{filter:?} IMM allocated {n} times in 200 steps");
    }
}

/// A failed step leaves no estimate: a non-finite reading makes the modes'
/// updates fail with a typed error, and the IMM then reports NaN, not a
/// mixture of half-stepped modes.
#[test]
fn after_a_failed_step_the_estimate_is_undefined() {
    let q = white_accel_q(0.05, DT) * 4.0;
    for filter in FILTERS {
        let params = ImmParams {
            filter,
            ..ImmParams::default()
        };
        let mut imm = imm_for(&params, pendulum(), q, Matrix1::new(SIGMA_Z * SIGMA_Z));
        imm.predict(&Vector1::new(0.0)).unwrap();
        assert!(imm.state().iter().all(|v| v.is_finite()));
        let err = imm.update(&Vector1::new(f64::NAN));
        assert!(err.is_err(), "{filter:?}: a NaN reading was accepted");
        assert!(
            imm.state().iter().all(|v| v.is_nan()),
            "{filter:?}: {:?}",
            imm.state()
        );
        assert!(imm.covariance().iter().all(|v| v.is_nan()));
        assert_eq!(imm.last_innovation(), None);
    }
}
