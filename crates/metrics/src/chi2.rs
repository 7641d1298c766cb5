//! χ² quantiles and consistency bands.
//!
//! If a filter is consistent, the NEES `ε_k = e_kᵀ P_k⁻¹ e_k` of an `n`-state
//! estimate is χ²(n). Averaged over `N` independent Monte-Carlo runs,
//! `N·ε̄_k ~ χ²(N·n)`, so the two-sided 95 % acceptance band of `ε̄_k` is
//!
//! ```text
//! [χ²_{N·n}(0.025) / N,  χ²_{N·n}(0.975) / N]
//! ```
//!
//! (for N = 100, n = 2: [1.63, 2.41]). The NIS is the same with `n` the
//! measurement dimension.

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Two-sided probability mass of every band in estlab.
pub const CONFIDENCE: f64 = 0.95;

/// The `p`-quantile of χ²(`dof`); `None` for `dof ≤ 0` or `p ∉ (0, 1)`.
pub fn chi2_quantile(dof: f64, p: f64) -> Option<f64> {
    if !(dof > 0.0 && dof.is_finite() && p > 0.0 && p < 1.0) {
        return None;
    }
    ChiSquared::new(dof).ok().map(|d| d.inverse_cdf(p))
}

/// A closed interval `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

impl Band {
    /// Whether `v` lies in `[lo, hi]` (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        v >= self.lo && v <= self.hi
    }
}

/// The two-sided 95 % band of the average of `runs` independent χ²(`dof`)
/// statistics: `[χ²_{runs·dof}(0.025)/runs, χ²_{runs·dof}(0.975)/runs]`.
/// `None` if `runs == 0` or `dof == 0`.
pub fn monte_carlo_band(runs: usize, dof: usize) -> Option<Band> {
    if runs == 0 || dof == 0 {
        return None;
    }
    let n = runs as f64;
    let total = n * dof as f64;
    let tail = (1.0 - CONFIDENCE) / 2.0;
    Some(Band {
        lo: chi2_quantile(total, tail)? / n,
        hi: chi2_quantile(total, 1.0 - tail)? / n,
    })
}

/// The one-sided 95 % upper bound of a single χ²(`dof`) statistic: the level a
/// single run's NEES exceeds on 5 % of steps if the filter is consistent.
pub fn single_run_upper(dof: usize) -> Option<f64> {
    chi2_quantile(dof as f64, CONFIDENCE)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round2(v: f64) -> f64 {
        (v * 100.0).round() / 100.0
    }

    #[test]
    fn bands_match_the_textbook() {
        // Bar-Shalom, Li & Kirubarajan §5.4 and docs/consistency.md.
        let b = monte_carlo_band(100, 2).unwrap();
        assert_eq!((round2(b.lo), round2(b.hi)), (1.63, 2.41));
        let b = monte_carlo_band(50, 2).unwrap();
        assert_eq!((round2(b.lo), round2(b.hi)), (1.48, 2.59));
        let b = monte_carlo_band(100, 1).unwrap();
        assert_eq!((round2(b.lo), round2(b.hi)), (0.74, 1.30));
    }

    #[test]
    fn chi2_2_quantile_is_closed_form() {
        // χ²(2) is exponential with mean 2: F⁻¹(p) = −2 ln(1 − p).
        for p in [0.025, 0.5, 0.95, 0.975] {
            let q = chi2_quantile(2.0, p).unwrap();
            assert!((q + 2.0 * (1.0 - p).ln()).abs() < 1e-9, "p = {p}: {q}");
        }
        assert!((single_run_upper(2).unwrap() - 5.991).abs() < 1e-3);
        assert!((single_run_upper(1).unwrap() - 3.841).abs() < 1e-3);
    }

    #[test]
    fn degenerate_inputs_are_none() {
        assert!(monte_carlo_band(0, 2).is_none());
        assert!(monte_carlo_band(10, 0).is_none());
        assert!(chi2_quantile(2.0, 1.0).is_none());
        assert!(chi2_quantile(-1.0, 0.5).is_none());
    }
}
