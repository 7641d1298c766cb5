//! Means, confidence intervals and RMSE.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// Root mean square of the finite values of `errors`; NaN if there are none.
pub fn rmse(errors: impl IntoIterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for e in errors.into_iter().filter(|e| e.is_finite()) {
        sum += e * e;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Mean of the finite values; NaN if there are none.
pub fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        sum += v;
        n += 1;
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// A sample mean with its two-sided 95 % Student-t confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanCi {
    /// Number of finite values used.
    pub n: usize,
    /// Sample mean (NaN if `n == 0`).
    pub mean: f64,
    /// Half-width `t_{n−1}(0.975)·s/√n` (NaN if `n < 2`).
    pub half_width: f64,
}

impl MeanCi {
    /// Lower end of the interval.
    pub fn lo(&self) -> f64 {
        self.mean - self.half_width
    }
    /// Upper end of the interval.
    pub fn hi(&self) -> f64 {
        self.mean + self.half_width
    }
}

/// Mean and 95 % confidence interval of the finite `values` (non-finite values,
/// e.g. a metric undefined in a run, are left out and not counted).
pub fn mean_ci(values: &[f64]) -> MeanCi {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let n = finite.len();
    if n == 0 {
        return MeanCi {
            n,
            mean: f64::NAN,
            half_width: f64::NAN,
        };
    }
    let m = finite.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return MeanCi {
            n,
            mean: m,
            half_width: f64::NAN,
        };
    }
    let var = finite.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .map(|d| d.inverse_cdf(0.975))
        .unwrap_or(f64::NAN);
    MeanCi {
        n,
        mean: m,
        half_width: t * (var / n as f64).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmse_of_a_known_sequence() {
        // errors 3, −4 → √((9 + 16)/2)
        assert_eq!(rmse([3.0, -4.0]), (12.5f64).sqrt());
        assert_eq!(rmse([1.0, f64::NAN, -1.0]), 1.0);
        assert!(rmse([]).is_nan());
    }

    #[test]
    fn confidence_interval_by_hand() {
        // 1, 2, 3, 4: mean 2.5, s² = 5/3, t₃(0.975) = 3.182446, hw = t·s/2.
        let ci = mean_ci(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(ci.mean, 2.5);
        let expected = 3.182_446_305_284_263 * (5.0f64 / 3.0).sqrt() / 2.0;
        assert!((ci.half_width - expected).abs() < 1e-9, "{}", ci.half_width);
        let one = mean_ci(&[7.0, f64::NAN]);
        assert_eq!((one.n, one.mean), (1, 7.0));
        assert!(one.half_width.is_nan());
    }
}
