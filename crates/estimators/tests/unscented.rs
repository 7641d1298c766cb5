//! The unscented transform against closed forms.

use estlab_estimators::{SigmaWeights, Stage, UkfParams, unscented_transform};
use nalgebra::{Matrix3, SMatrix, Vector1, Vector2, Vector3};

fn parameter_sets() -> Vec<UkfParams> {
    vec![
        UkfParams::default(),
        UkfParams {
            alpha: 0.5,
            beta: 2.0,
            kappa: Some(0.0),
        },
        UkfParams {
            alpha: 1e-2,
            beta: 2.0,
            kappa: Some(1.0),
        },
        UkfParams {
            alpha: 1.0,
            beta: 0.0,
            kappa: Some(0.5),
        },
    ]
}

#[test]
fn weights_sum_to_one_and_match_their_definition() {
    for n in [1, 2, 3, 8] {
        for params in parameter_sets() {
            let w = SigmaWeights::new(n, &params).unwrap();
            assert!(
                (w.mean_sum(n) - 1.0).abs() < 1e-9 * w.mean0.abs().max(1.0),
                "{n} {params:?}"
            );
            let kappa = params.kappa.unwrap_or(3.0 - n as f64);
            let lambda = params.alpha.powi(2) * (n as f64 + kappa) - n as f64;
            assert_eq!(w.lambda, lambda);
            assert_eq!(w.cov0, w.mean0 + 1.0 - params.alpha.powi(2) + params.beta);
        }
    }
    // Defaults α = 1, β = 2, κ = 3 − n for n = 2: λ = 1, W0m = 1/3, W0c = 7/3, Wi = 1/6.
    let w = SigmaWeights::new(2, &UkfParams::default()).unwrap();
    assert_eq!((w.lambda, w.n_plus_lambda), (1.0, 3.0));
    assert!((w.mean0 - 1.0 / 3.0).abs() < 1e-15 && (w.cov0 - 7.0 / 3.0).abs() < 1e-15);
    assert!((w.other - 1.0 / 6.0).abs() < 1e-15);
}

#[test]
fn n_plus_lambda_must_be_positive() {
    let bad = UkfParams {
        alpha: 1.0,
        beta: 2.0,
        kappa: Some(-2.5),
    }; // n + κ < 0 for n = 2
    assert!(SigmaWeights::new(2, &bad).is_err());
}

#[test]
fn linear_map_is_reproduced_exactly() {
    let a = SMatrix::<f64, 2, 3>::new(1.0, -2.0, 0.5, 0.3, 4.0, -1.0);
    let b = Vector2::new(0.7, -3.0);
    let x = Vector3::new(0.2, -1.0, 3.0);
    let l = Matrix3::new(1.0, 0.0, 0.0, 0.4, 2.0, 0.0, -0.3, 0.1, 0.5);
    let p = l * l.transpose();
    for params in parameter_sets() {
        let w = SigmaWeights::new(3, &params).unwrap();
        let m = unscented_transform(Stage::Predict, &x, &p, &w, |s| a * s + b).unwrap();
        let tol = 1e-12 * (1.0 + w.mean0.abs());
        assert!((m.mean - (a * x + b)).abs().max() < tol, "{params:?} mean");
        assert!(
            (m.cov - a * p * a.transpose()).abs().max() < tol * 10.0,
            "{params:?} cov"
        );
        assert!(
            (m.cross - p * a.transpose()).abs().max() < tol * 10.0,
            "{params:?} cross"
        );
    }
}

#[test]
fn square_of_a_gaussian_has_the_closed_form_moments() {
    // y = x², x ~ N(m, σ²): E y = m² + σ², Var y = 4m²σ² + 2σ⁴. With n = 1, α = 1,
    // κ = 2 the points are m ± √3σ (they match the fourth moment 3σ⁴), so the mean
    // is exact and with β = 0 the variance too; β = 2 adds exactly 2σ⁴.
    let (m, s2) = (0.8, 0.09);
    for (beta, extra) in [(0.0, 0.0), (2.0, 2.0 * s2 * s2)] {
        let w = SigmaWeights::new(
            1,
            &UkfParams {
                alpha: 1.0,
                beta,
                kappa: Some(2.0),
            },
        )
        .unwrap();
        let x = Vector1::new(m);
        let p = nalgebra::Matrix1::new(s2);
        let r =
            unscented_transform(Stage::Predict, &x, &p, &w, |v| Vector1::new(v[0] * v[0])).unwrap();
        assert!((r.mean[0] - (m * m + s2)).abs() < 1e-14);
        let var = 4.0 * m * m * s2 + 2.0 * s2 * s2 + extra;
        assert!(
            (r.cov[(0, 0)] - var).abs() < 1e-14,
            "β = {beta}: {} vs {var}",
            r.cov[(0, 0)]
        );
    }
}
