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

/// The median of the finite `values` (NaN if none).
pub fn median(values: &[f64]) -> f64 {
    median_of_sorted(&finite_sorted(values))
}

fn finite_sorted(values: &[f64]) -> Vec<f64> {
    let mut f: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    f.sort_by(f64::total_cmp);
    f
}

fn median_of_sorted(f: &[f64]) -> f64 {
    let n = f.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => f[n / 2],
        _ => 0.5 * (f[n / 2 - 1] + f[n / 2]),
    }
}

/// A sample median with its distribution-free 95 % confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MedianCi {
    /// Number of finite values used.
    pub n: usize,
    /// Sample median (NaN if `n == 0`).
    pub median: f64,
    /// Lower end, the `j`-th smallest value (NaN if `n < 6`, too few for 95 %).
    pub lo: f64,
    /// Upper end, the `j`-th largest value (NaN if `n < 6`).
    pub hi: f64,
}

/// Median of the finite `values` and its 95 % interval from the order
/// statistics (Conover 1999, §3.2): with `B ~ Binomial(n, ½)`, `j` is the
/// largest rank with `P(B ≤ j − 1) ≤ 0.025`, and `[x₍ⱼ₎, x₍ₙ₊₁₋ⱼ₎]` covers the
/// median with probability at least 95 %, whatever the distribution. A few
/// runs far off (a filter that lost the trajectory) move the mean and its
/// t-interval; they move this by at most a rank or two.
pub fn median_ci(values: &[f64]) -> MedianCi {
    use statrs::distribution::{Binomial, DiscreteCDF};
    let f = finite_sorted(values);
    let n = f.len();
    let median = median_of_sorted(&f);
    let mut j = 0;
    if let Ok(b) = Binomial::new(0.5, n as u64) {
        while j < n / 2 && b.cdf(j as u64) <= 0.025 {
            j += 1;
        }
    }
    let (lo, hi) = if j == 0 {
        (f64::NAN, f64::NAN)
    } else {
        (f[j - 1], f[n - j])
    };
    MedianCi { n, median, lo, hi }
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

    #[test]
    fn median_interval_has_the_textbook_ranks() {
        // Conover's table: n = 10 gives ranks 2 and 9 (P(B ≤ 1) = 11/1024,
        // P(B ≤ 2) = 56/1024 > 0.025); n = 100 gives 40 and 61
        // (P(B ≤ 39) = 0.0176, P(B ≤ 40) = 0.0284).
        let ten: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        let m = median_ci(&ten);
        assert_eq!((m.n, m.median, m.lo, m.hi), (10, 5.5, 2.0, 9.0));
        let hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        let m = median_ci(&hundred);
        assert_eq!((m.median, m.lo, m.hi), (50.5, 40.0, 61.0));
        // Five values are too few for 95 % (P(B = 0) = 1/32 > 0.025); six are
        // just enough (1/64), with the extremes as the interval.
        let m = median_ci(&[3.0, 1.0, 2.0, 5.0, 4.0]);
        assert_eq!(m.median, 3.0);
        assert!(m.lo.is_nan() && m.hi.is_nan());
        let m = median_ci(&[6.0, 1.0, 2.0, 5.0, 4.0, 3.0]);
        assert_eq!((m.median, m.lo, m.hi), (3.5, 1.0, 6.0));
        // Non-finite values are left out; a far-off run in place of the
        // largest leaves it where it was.
        let mut v = hundred.clone();
        v.push(f64::NAN);
        v[99] = 1e9;
        assert_eq!(median_ci(&v).median, 50.5);
        assert!(median_ci(&[]).median.is_nan());
    }
}
