//! Consistency without ground truth (`docs/consistency.md`, "Without ground
//! truth"; Bar-Shalom, Li & Kirubarajan §5.4): what a real log allows, where
//! only the innovations `ν_k` and their predicted covariances `S_k` are known.
//!
//! With `K` updates and the innovations normalised as `e_k = ν_k/√S_k`:
//! - the time-averaged NIS of one run, `(1/K)·Σ ν_kᵀS_k⁻¹ν_k`, whose `K·m`
//!   multiple is χ²(K·m) for a consistent filter: band
//!   [`crate::chi2::monte_carlo_band`]`(K, m)`;
//! - the normalised autocorrelation at lag `j`,
//!   `ρ̄(j) = Σ_k e_k·e_{k+j} / √(Σ_k e_k² · Σ_k e_{k+j}²)`, about N(0, 1/K) for
//!   white innovations: band ±1.96/√K;
//! - the Ljung–Box statistic `Q = K(K+2)·Σ_{j=1..L} r_j²/(K−j)`, with `r_j` the
//!   sample autocorrelation of `e` about its mean, χ²(L) under whiteness; its
//!   p-value `1 − F_{χ²(L)}(Q)`.

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The default number of lags (`L`).
pub const LAGS: usize = 10;

/// `e_k = ν_k/√S_k` of scalar innovations; `None` where `S_k ≤ 0` or a value is
/// not finite (the caller decides what a missing one means).
pub fn normalise(nu: &[f64], s: &[f64]) -> Vec<Option<f64>> {
    nu.iter()
        .zip(s)
        .map(|(&n, &v)| (v > 0.0 && n.is_finite() && v.is_finite()).then(|| n / v.sqrt()))
        .collect()
}

/// `ρ̄(j)` for `j = 1..=lags` (NaN for a lag with no pairs or a zero sum).
pub fn normalised_autocorrelation(e: &[f64], lags: usize) -> Vec<f64> {
    (1..=lags)
        .map(|j| {
            if j >= e.len() {
                return f64::NAN;
            }
            let (mut num, mut a, mut b) = (0.0, 0.0, 0.0);
            for k in 0..e.len() - j {
                num += e[k] * e[k + j];
                a += e[k] * e[k];
                b += e[k + j] * e[k + j];
            }
            num / (a * b).sqrt()
        })
        .collect()
}

/// The ±1.96/√K band of [`normalised_autocorrelation`] for `K` innovations.
pub fn autocorrelation_band(k: usize) -> f64 {
    1.959_963_984_540_054 / (k as f64).sqrt()
}

/// The Ljung–Box statistic and p-value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LjungBox {
    /// `Q`.
    pub q: f64,
    /// `1 − F_{χ²(L)}(Q)`.
    pub p: f64,
    /// The sample autocorrelations `r_1 … r_L` are not kept; `L`.
    pub lags: usize,
}

/// The sample autocorrelations about the mean, `r_j = Σ_{k≥j} (e_k − ē)(e_{k−j} − ē)
/// / Σ_k (e_k − ē)²`, `j = 1..=lags` (the "unadjusted" estimate).
pub fn sample_autocorrelation(e: &[f64], lags: usize) -> Vec<f64> {
    let n = e.len();
    let mean = e.iter().sum::<f64>() / n as f64;
    let d: Vec<f64> = e.iter().map(|x| x - mean).collect();
    let c0: f64 = d.iter().map(|x| x * x).sum();
    (1..=lags)
        .map(|j| {
            if j >= n {
                return f64::NAN;
            }
            (j..n).map(|k| d[k] * d[k - j]).sum::<f64>() / c0
        })
        .collect()
}

/// Ljung–Box over `lags` lags; `None` with fewer than `lags + 2` values.
pub fn ljung_box(e: &[f64], lags: usize) -> Option<LjungBox> {
    let k = e.len();
    if lags == 0 || k < lags + 2 {
        return None;
    }
    let r = sample_autocorrelation(e, lags);
    let kf = k as f64;
    let q = kf
        * (kf + 2.0)
        * r.iter()
            .enumerate()
            .map(|(i, rj)| rj * rj / (kf - (i + 1) as f64))
            .sum::<f64>();
    let p = ChiSquared::new(lags as f64).ok()?.sf(q);
    Some(LjungBox { q, p, lags })
}

/// Whether the innovations of one run fail the whiteness test at 5 %: the
/// Ljung–Box p-value is below 0.05.
pub fn whiteness_rejected(lb: &LjungBox) -> bool {
    lb.p < 0.05
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sine_is_strongly_correlated_and_an_alternating_sequence_anti() {
        let e: Vec<f64> = (0..200).map(|k| (k as f64 * 0.1).sin()).collect();
        let rho = normalised_autocorrelation(&e, 3);
        assert!(rho[0] > 0.99, "{rho:?}");
        let alt: Vec<f64> = (0..200)
            .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let rho = normalised_autocorrelation(&alt, 2);
        assert!((rho[0] + 1.0).abs() < 1e-12 && (rho[1] - 1.0).abs() < 1e-12);
        let lb = ljung_box(&alt, 10).unwrap();
        assert!(lb.p < 1e-10 && whiteness_rejected(&lb));
    }

    #[test]
    fn too_short_has_no_statistic() {
        assert!(ljung_box(&[1.0, 2.0, 3.0], 10).is_none());
        assert!((autocorrelation_band(100) - 0.196).abs() < 1e-3);
    }
}
