//! What the sampling estimators (`enkf`, `pf`) share: their own random
//! streams, square roots of noise covariances, and sample moments.

use crate::{EstimatorError, Stage, check_finite, check_state, symmetrise};
use nalgebra::{Cholesky, DMatrix, SMatrix, SVector, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The random stream of estimator `label` in the run with seed `run_seed`.
///
/// ChaCha8 keyed by the run seed, as the plant's streams are (`estlab-sim`'s
/// `noise` module), but on ChaCha's stream `2⁶³ | FNV-1a(label) >> 1`: the
/// plant's streams are 1–4, so an estimator's draws never touch the plant's or
/// the sensor's, two labels get independent streams, and the same (seed, label)
/// gives the same draws on any machine and thread count.
pub fn estimator_rng(run_seed: u64, label: &str) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(run_seed);
    rng.set_stream((1 << 63) | (fnv1a(label.as_bytes()) >> 1));
    rng
}

/// 64-bit FNV-1a: a fixed, documented hash (std's hasher may change between
/// Rust releases; this may not).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A square root `L` with `L·Lᵀ = A` of a symmetric positive semi-definite `A`:
/// the lower Cholesky factor when `A` is positive definite, otherwise
/// `V·√max(Λ, 0)` from its eigen-decomposition (so `Q = 0`, no process noise,
/// is allowed). `None` when `A` is not finite.
pub fn sqrt_psd<const N: usize>(a: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    if let Some(c) = Cholesky::new(*a) {
        return Some(c.unpack());
    }
    let (values, vectors) = symmetric_eigen(a);
    let mut l = vectors;
    for (j, lambda) in values.iter().enumerate() {
        let s = lambda.max(0.0).sqrt();
        l.column_mut(j).scale_mut(s);
    }
    Some(l)
}

/// Eigenvalues and eigenvectors of a symmetric matrix (nalgebra's symmetric
/// QR algorithm; on a heap copy, because its fixed-size form is not generic
/// over every `N`). Used at construction and by the adaptive filters' floors.
pub(crate) fn symmetric_eigen<const N: usize>(
    a: &SMatrix<f64, N, N>,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let e = SymmetricEigen::new(DMatrix::from_column_slice(N, N, a.as_slice()));
    (
        SVector::<f64, N>::from_column_slice(e.eigenvalues.as_slice()),
        SMatrix::<f64, N, N>::from_column_slice(e.eigenvectors.as_slice()),
    )
}

/// A vector of standard normals.
#[inline]
pub(crate) fn normals<const K: usize>(rng: &mut ChaCha8Rng) -> SVector<f64, K> {
    SVector::<f64, K>::from_fn(|_, _| StandardNormal.sample(rng))
}

/// Fills `out` with standard normals, vector by vector and component by
/// component: the same draws, in the same order, as calling [`normals`] once per
/// element. Drawing them in one tight loop, before the loop that uses them, lets
/// the generator's work overlap instead of sitting between each member's
/// transition and the next.
pub(crate) fn fill_normals<const K: usize>(rng: &mut ChaCha8Rng, out: &mut [SVector<f64, K>]) {
    for v in out.iter_mut() {
        for c in v.iter_mut() {
            *c = StandardNormal.sample(rng);
        }
    }
}

/// Every member through the model, plus `chol(Q)·εᵢ` (drawn into `noise`
/// first, [`fill_normals`]) unless the model is `deterministic` (Q = 0: no
/// draw); returns the moments summed on the way. The predict of `enkf`,
/// `etkf` and `letkf`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn propagate<Mdl, const N: usize, const M: usize, const U: usize>(
    model: &Mdl,
    members: &mut [SVector<f64, N>],
    noise: &mut [SVector<f64, N>],
    q_sqrt: &SMatrix<f64, N, N>,
    deterministic: bool,
    rng: &mut ChaCha8Rng,
    u: &SVector<f64, U>,
) -> RunningMoments<N>
where
    Mdl: estlab_model::Model<N, M, U>,
{
    let mut moments = RunningMoments::new();
    model.transition_all(members, u);
    if deterministic {
        for x in members.iter() {
            moments.add(x, 1.0);
        }
    } else {
        fill_normals(rng, noise);
        for (x, e) in members.iter_mut().zip(noise.iter()) {
            *x += q_sqrt * e;
            moments.add(x, 1.0);
        }
    }
    moments
}

/// Sample mean and unbiased sample covariance (`1/(N−1)`) of `xs`.
pub(crate) fn sample_moments<const N: usize>(
    xs: &[SVector<f64, N>],
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let count = xs.len() as f64;
    let mean = xs.iter().fold(SVector::<f64, N>::zeros(), |a, x| a + x) / count;
    let mut cov = SMatrix::<f64, N, N>::zeros();
    for x in xs {
        let d = x - mean;
        cov.ger(1.0, &d, &d, 1.0);
    }
    (mean, cov / (count - 1.0))
}

/// The moments of vectors summed in the pass that produces them, about a
/// shift `c` (the first vector added): `Σwᵢdᵢ` and `Σwᵢdᵢdᵢᵀ` with
/// `dᵢ = xᵢ − c`. With `c` inside the cloud the subtraction in
/// [`Self::unbiased`] and [`Self::weighted`] loses no more than a bit or two
/// (the textbook one-pass formula about 0 can lose all of them).
pub(crate) struct RunningMoments<const N: usize> {
    shift: Option<SVector<f64, N>>,
    count: usize,
    sum: SVector<f64, N>,
    outer: SMatrix<f64, N, N>,
}

impl<const N: usize> RunningMoments<N> {
    pub(crate) fn new() -> Self {
        Self {
            shift: None,
            count: 0,
            sum: SVector::zeros(),
            outer: SMatrix::zeros(),
        }
    }

    #[inline]
    pub(crate) fn add(&mut self, x: &SVector<f64, N>, w: f64) {
        let c = *self.shift.get_or_insert(*x);
        let d = x - c;
        self.count += 1;
        self.sum.axpy(w, &d, 1.0);
        self.outer.ger(w, &d, &d, 1.0);
    }

    /// Sample mean and unbiased covariance (`1/(N−1)`) of vectors added with
    /// weight 1, as [`sample_moments`].
    pub(crate) fn unbiased(&self) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        let n = self.count as f64;
        let m = self.sum / n;
        let cov = (self.outer - m * self.sum.transpose()) / (n - 1.0);
        (self.shift.unwrap_or_else(SVector::zeros) + m, cov)
    }

    /// Weighted mean and covariance of vectors added with weights summing to
    /// 1, as [`weighted_moments`].
    pub(crate) fn weighted(&self) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        let cov = self.outer - self.sum * self.sum.transpose();
        (self.shift.unwrap_or_else(SVector::zeros) + self.sum, cov)
    }
}

/// The state and covariance a sampling filter reports from its moments: `p`
/// symmetrised, if both are finite and `p` is positive definite.
pub(crate) fn checked_moments<const N: usize>(
    stage: Stage,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>), EstimatorError> {
    let p = symmetrise(&p);
    check_state(stage, &x, &p)?;
    Ok((x, p))
}

/// [`checked_moments`] for the sample moments of `members` vectors: with more
/// members than states the covariance must be positive definite; with at
/// most as many it has rank `members − 1 < N` by construction (an EnKF of 24
/// members on 40 states), and only finite entries and a non-negative diagonal
/// are required. Its NEES is then undefined.
pub(crate) fn checked_ensemble_moments<const N: usize>(
    stage: Stage,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    members: usize,
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>), EstimatorError> {
    if members > N {
        return checked_moments(stage, x, p);
    }
    let p = symmetrise(&p);
    check_finite(stage, &x, &p)?;
    if !(0..N).all(|i| p[(i, i)] >= 0.0) {
        return Err(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance",
        });
    }
    Ok((x, p))
}

/// Weighted mean and covariance `Σ wᵢ(xᵢ − x̄)(xᵢ − x̄)ᵀ` (weights summing to 1).
pub(crate) fn weighted_moments<const N: usize>(
    xs: &[SVector<f64, N>],
    w: &[f64],
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let mean = xs
        .iter()
        .zip(w)
        .fold(SVector::<f64, N>::zeros(), |a, (x, wi)| a + x * *wi);
    let mut cov = SMatrix::<f64, N, N>::zeros();
    for (x, wi) in xs.iter().zip(w) {
        let d = x - mean;
        cov.ger(*wi, &d, &d, 1.0);
    }
    (mean, cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;
    use rand::Rng;

    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // From the FNV reference (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn labels_get_their_own_streams_and_seeds_theirs() {
        let draw = |seed, label| estimator_rng(seed, label).next_u64();
        assert_eq!(draw(7, "enkf"), draw(7, "enkf"));
        assert_ne!(draw(7, "enkf"), draw(7, "pf"));
        assert_ne!(draw(7, "enkf"), draw(8, "enkf"));
        // Not one of the plant's streams (1–4 on the same key).
        let mut plant = ChaCha8Rng::seed_from_u64(7);
        for s in 1..=4 {
            plant.set_stream(s);
            plant.set_word_pos(0);
            assert_ne!(plant.next_u64(), draw(7, "enkf"));
        }
    }

    #[test]
    fn running_moments_match_the_two_pass_ones() {
        // A cloud far from the origin (θ ≈ 1e3 rad, spread 1e-3): the one-pass
        // sums about 0 would keep about 4 of the covariance's 16 digits (an
        // error near 1e-10 against the 1e-15 allowed); about the first member,
        // nearly all.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let xs: Vec<SVector<f64, 2>> = (0..500)
            .map(|_| SVector::<f64, 2>::new(1e3, -2.0) + normals::<2>(&mut rng) * 1e-3)
            .collect();
        let w: Vec<f64> = (0..500).map(|i| (1 + i % 7) as f64).collect();
        let total: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|v| v / total).collect();
        let (mut plain, mut weighted) = (RunningMoments::new(), RunningMoments::new());
        for (x, wi) in xs.iter().zip(&w) {
            plain.add(x, 1.0);
            weighted.add(x, *wi);
        }
        let close = |a: (SVector<f64, 2>, Matrix2<f64>), b: (SVector<f64, 2>, Matrix2<f64>)| {
            assert!((a.0 - b.0).abs().max() <= 1e-12 * 1e3, "{} vs {}", a.0, b.0);
            assert!((a.1 - b.1).abs().max() <= 1e-9 * 1e-6, "{} vs {}", a.1, b.1);
        };
        close(plain.unbiased(), sample_moments(&xs));
        close(weighted.weighted(), weighted_moments(&xs, &w));
    }

    #[test]
    fn square_root_of_semi_definite_matrices() {
        let a = Matrix2::new(4.0, 2.0, 2.0, 3.0);
        let l = sqrt_psd(&a).unwrap();
        assert!((l * l.transpose() - a).abs().max() < 1e-14);
        let singular = Matrix2::new(1.0, 1.0, 1.0, 1.0);
        let l = sqrt_psd(&singular).unwrap();
        assert!((l * l.transpose() - singular).abs().max() < 1e-14);
        assert!((sqrt_psd(&Matrix2::zeros()).unwrap()).abs().max() == 0.0);
        assert!(sqrt_psd(&Matrix2::new(f64::NAN, 0.0, 0.0, 1.0)).is_none());
    }
}
