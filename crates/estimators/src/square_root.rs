//! Kernels shared by the square-root filters (`sr-ukf`, `sr-ckf`, `sr-ekf`):
//! Householder triangularisation of a wide pre-array, the Cholesky rank-one
//! update and downdate, and the checks on a propagated factor.
//!
//! **Sign convention.** Every factor these kernels produce is lower triangular
//! with a non-negative diagonal (positive whenever `S·Sᵀ` is positive definite),
//! so it *is* the Cholesky factor of `S·Sᵀ`: the sigma points drawn from it are
//! those the full-covariance filters draw from `chol(P)`.
//!
//! The pre-arrays have `N + M` rows and up to `3N + M` columns, sizes that
//! stable Rust cannot write as const-generic sums, so they live in buffers
//! allocated once, when the filter is built, and reused by every step (no step
//! allocates): row-major ([`Tria`], `sr-ckf` and `sr-ekf`), or by columns of a
//! fixed number of rows ([`Columns`], `sr-ukf`, whose pre-arrays have `N` or `M`
//! rows).

use crate::{EstimatorError, Stage, all_present};
use nalgebra::{Cholesky, SMatrix, SVector};

/// Whether [`cholesky_rank_one`] adds or removes `v·vᵀ`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RankOne {
    /// `S·Sᵀ + v·vᵀ` (Givens rotations; cannot fail on finite input).
    Update,
    /// `S·Sᵀ − v·vᵀ` (hyperbolic rotations; fails when the result would not be
    /// positive definite).
    Downdate,
}

/// Replaces the lower-triangular `s` (non-negative diagonal) by the lower
/// Cholesky factor of `s·sᵀ ± v·vᵀ`, in place, in `O(N²)`:
///
/// ```text
/// for k = 0…N−1:
///   update:   r = √(s_kk² + v_k²),  c = s_kk/r,  σ = v_k/r     (hypot if r ∉ (1e-150, 1e150))
///             s_ik ← c·s_ik + σ·v_i,   v_i ← c·v_i − σ·s_ik     (i > k, old s_ik)
///   downdate: r = √((s_kk − v_k)(s_kk + v_k)),  c = r/s_kk,  σ = v_k/s_kk
///             s_ik ← (s_ik − σ·v_i)/c, v_i ← c·v_i − σ·s_ik     (i > k, new s_ik)
///   s_kk ← r
/// ```
///
/// A downdate with `s_kk² − v_k² ≤ 0` at some `k` would lose positive
/// definiteness: that is [`EstimatorError::NotPositiveDefinite`] with the given
/// `stage` and `what`, before anything non-finite is computed (`s` is then
/// partly updated and must not be used). A non-finite `v` is
/// [`EstimatorError::NonFinite`].
#[inline]
pub fn cholesky_rank_one<const N: usize>(
    s: &mut SMatrix<f64, N, N>,
    v: &SVector<f64, N>,
    kind: RankOne,
    stage: Stage,
    what: &'static str,
) -> Result<(), EstimatorError> {
    if !v.iter().all(|e| e.is_finite()) {
        return Err(EstimatorError::NonFinite { stage, what });
    }
    let mut x = *v;
    for k in 0..N {
        let xk = x[k];
        let skk = s[(k, k)];
        match kind {
            RankOne::Update => {
                // √(s² + x²) by the hardware square root; `hypot`, which
                // scales to avoid overflow and underflow, costs several times
                // more and is needed only where s² + x² could overflow or
                // lose digits to underflow (NaN also goes to `hypot`).
                let r = match (skk * skk + xk * xk).sqrt() {
                    r if r > 1e-150 && r < 1e150 => r,
                    _ => skk.hypot(xk),
                };
                // x_k = 0 needs no branch of its own (it comes and goes at
                // random, the zeroth sigma point's first offset being an exact
                // 0 about half the time, which no branch predictor follows):
                // then, s_kk being ≥ 0 (this function's precondition),
                // r = √(s_kk²) or `hypot(s_kk, 0)` is s_kk exactly, c = 1 and
                // σ = 0: the identity rotation, which leaves s and x as they
                // were (up to the sign of a zero). Only r = 0 (s_kk = x_k = 0)
                // would give c = NaN; it is the identity too.
                let (c, sn) = if r > 0.0 {
                    (skk / r, xk / r)
                } else {
                    (1.0, 0.0)
                };
                s[(k, k)] = r;
                for i in k + 1..N {
                    let (sik, xi) = (s[(i, k)], x[i]);
                    s[(i, k)] = c * sik + sn * xi;
                    x[i] = c * xi - sn * sik;
                }
            }
            RankOne::Downdate => {
                if xk == 0.0 {
                    // The identity rotation: column k and x unchanged (also
                    // where s_kk = 0, which would otherwise be refused).
                    continue;
                }
                let r2 = (skk - xk) * (skk + xk);
                // `!(a > 0)` also rejects NaN.
                if !(skk > 0.0 && r2 > 0.0) {
                    return Err(EstimatorError::NotPositiveDefinite { stage, what });
                }
                let r = r2.sqrt();
                let (c, sn) = (r / skk, xk / skk);
                s[(k, k)] = r;
                for i in k + 1..N {
                    let sik = (s[(i, k)] - sn * x[i]) / c;
                    s[(i, k)] = sik;
                    x[i] = c * x[i] - sn * sik;
                }
            }
        }
    }
    Ok(())
}

/// `σ = ‖x[1..]‖²` outside this range is rescaled before the reflector is
/// formed ([`rescale`]): below it `β = 2/‖v‖²` would overflow (a covariance
/// whose variance in some direction decays towards 0, as a deterministic
/// model's does), above it `‖x‖²` would. A tail still below it after the
/// rescaling (below 10⁻¹⁴⁰ of the row's diagonal entry) is dropped: `‖x‖`
/// rounds to `|x0|` anyway.
const SIGMA_SAFE: std::ops::RangeInclusive<f64> = 1e-280..=1e280;

/// `x·2ᵏ` in two steps, so that neither factor overflows for `|k| ≤ 2046`
/// (the rescaling's `k` is at most 1074 in size).
#[inline]
fn times_pow2(x: f64, k: i32) -> f64 {
    let h = k / 2;
    x * 2f64.powi(h) * 2f64.powi(k - h)
}

/// For a row whose `σ` is outside [`SIGMA_SAFE`]: the power of two `k` with
/// `max|xⱼ|·2ᵏ ∈ [1, 2)` (`m` that maximum, positive and finite), by which
/// the row's entries from the diagonal on are multiplied before the reflector
/// is formed. A Householder vector's scale does not change its reflection, so
/// the reflection is the same; its diagonal `‖x‖` is then scaled back by `2⁻ᵏ`.
#[inline]
fn rescale(m: f64) -> i32 {
    -(m.log2().floor() as i32)
}

/// The Householder reflector of a row tail `x = [x0, x[1..]]` with
/// `σ = ‖x[1..]‖² > 0`: `(‖x‖, v0, β)` with `v = [v0, x[1..]]` and
/// `β = 2/‖v‖²`, `v0` computed as `−σ/(x0 + ‖x‖)` when `x0 > 0` so that it does
/// not cancel. Shared by both triangularisations, which are then the same
/// operations in the same order.
#[inline(always)]
fn reflector(x0: f64, sigma: f64) -> (f64, f64, f64) {
    let norm = tail_norm(x0, sigma);
    let v0 = if x0 <= 0.0 {
        x0 - norm
    } else {
        -sigma / (x0 + norm)
    };
    (norm, v0, 2.0 / (v0 * v0 + sigma))
}

/// `‖x‖ = √(x0² + σ)`, the reflector's diagonal entry; alone for the last row,
/// which has no row below it to reflect (its `v0` and `β` would go unused).
#[inline(always)]
fn tail_norm(x0: f64, sigma: f64) -> f64 {
    (x0 * x0 + sigma).sqrt()
}

/// `Σ aᵢ·bᵢ` over the shorter of the two, placed after `skip` zero terms:
/// the term at position `p = skip + i` of the whole sum goes to partial sum
/// `p mod 4`, and the four are added as `(s₀ + s₁) + (s₂ + s₃)`. A fixed
/// order the compiler can vectorise, in which zero terms change nothing
/// (a partial sum starts at +0 and adding ±0 leaves it as it was), wherever
/// they are: leading ones given by `skip`, which keeps
/// [`lower_triangularise_led`] the generic triangularisation to the bit,
/// and trailing ones, which keeps `[F·S, 0]`'s factor `[F·S]`'s.
/// `Columns::triangularise` adds its terms in the same order.
#[inline]
fn dot(a: &[f64], b: &[f64], skip: usize) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    // Terms before the first position that is a multiple of 4.
    let head = ((4 - skip % 4) % 4).min(n);
    let mut s = [0.0f64; 4];
    for j in 0..head {
        s[(j + skip) % 4] += a[j] * b[j];
    }
    let (ca, cb) = (a[head..].chunks_exact(4), b[head..].chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            s[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        s[l] += x * y;
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// Lower-triangularises the row-major `rows × cols` matrix `a` (`cols ≥ rows`)
/// in place by Householder reflections applied from the right: `a ← a·Θ` with
/// `Θ` orthogonal, so `a·aᵀ` is unchanged, and afterwards `a = [L, 0]` with `L`
/// lower triangular, `L_ii ≥ 0`. This is the `R` of a QR factorisation of `aᵀ`,
/// transposed (`tria(A)` of the square-root filtering literature).
///
/// Each reflection maps the tail `x = a[i, i..]` of row `i` to `‖x‖·e₁` with
/// `v = x − ‖x‖e₁`, whose first entry is computed as `−σ/(x₀ + ‖x‖)` when
/// `x₀ > 0` (`σ = ‖x[1..]‖²`; Golub & Van Loan, Algorithm 5.1.1) so that it does
/// not cancel. Non-finite input propagates to the output (which the filters'
/// factor checks report).
///
/// # Panics
/// If `cols < rows` or `a` is shorter than `rows·cols` (a programming error).
pub fn lower_triangularise(a: &mut [f64], rows: usize, cols: usize) {
    lower_triangularise_led(a, rows, cols, 0);
}

/// [`lower_triangularise`] of a pre-array whose first `lead` rows hold a
/// lower-triangular block in its first `lead` columns, with zeros below it
/// in those columns: the update's `[[√R, H·S], [0, S]]` with `lead = m`.
/// Row `i < lead`'s reflector then has zeros in columns `i + 1 … lead − 1`,
/// and every reflection keeps them zero in the rows below, so they are
/// skipped: the same reflections, their sums without the zero terms, at
/// `m + n + 1` instead of up to `2(m + n)` entries a row for the first
/// `lead` rows. `lead = 0` is [`lower_triangularise`].
///
/// # Panics
/// As [`lower_triangularise`], or if `lead > rows`.
pub fn lower_triangularise_led(a: &mut [f64], rows: usize, cols: usize, lead: usize) {
    assert!(
        cols >= rows && a.len() >= rows * cols && lead <= rows,
        "lower_triangularise: {rows} × {cols} in {} entries, lead {lead}",
        a.len()
    );
    for i in 0..rows {
        // Where the reflector's tail starts: past the zeros of a led row.
        let t0 = if i < lead { lead } else { i + 1 };
        // The zeros skipped before the tail (a led row's).
        let skip = t0 - (i + 1);
        let (head, below) = a[..rows * cols].split_at_mut((i + 1) * cols);
        let row = &mut head[i * cols..];
        let x0 = row[i];
        let sigma = dot(&row[t0..], &row[t0..], skip);
        let tail = if SIGMA_SAFE.contains(&sigma) || sigma.is_nan() {
            f64::NAN
        } else {
            row[t0..].iter().fold(0.0f64, |m, e| m.max(e.abs()))
        };
        // Outside the safe range with a finite tail: rescaled. (An infinite
        // entry propagates to the factor, which the filters' checks report.)
        let (x0, sigma, k) = if !tail.is_finite() || !x0.is_finite() {
            (x0, sigma, 0)
        } else {
            if tail == 0.0 {
                // Already [x0, 0, …]: at most a sign flip of column i.
                if x0 < 0.0 {
                    row[i] = -x0;
                    for r in below.chunks_exact_mut(cols) {
                        r[i] = -r[i];
                    }
                }
                continue;
            }
            let k = rescale(tail.max(x0.abs()));
            for e in row[t0..].iter_mut() {
                *e = times_pow2(*e, k);
            }
            let sigma = dot(&row[t0..], &row[t0..], skip);
            if sigma < *SIGMA_SAFE.start() {
                // The tail is below 10⁻¹⁴⁰ of x0: dropped, as the rounding of
                // ‖x‖ would drop it (the reflector's β would overflow).
                row[t0..].fill(0.0);
                if x0 < 0.0 {
                    row[i] = -x0;
                    for r in below.chunks_exact_mut(cols) {
                        r[i] = -r[i];
                    }
                }
                continue;
            }
            (times_pow2(x0, k), sigma, k)
        };
        if below.is_empty() {
            // The last row: nothing below it to reflect, only its norm.
            let norm = tail_norm(x0, sigma);
            row[i] = if k == 0 { norm } else { times_pow2(norm, -k) };
            row[t0..].fill(0.0);
            continue;
        }
        let (norm, v0, beta) = reflector(x0, sigma);
        let norm = if k == 0 { norm } else { times_pow2(norm, -k) };
        let v_tail = &row[t0..];
        for r in below.chunks_exact_mut(cols) {
            let (r_head, r_tail) = r[i..].split_at_mut(t0 - i);
            let proj = r_head[0] * v0 + dot(r_tail, v_tail, skip);
            let f = beta * proj;
            if f != 0.0 {
                r_head[0] -= f * v0;
                for (e, vj) in r_tail.iter_mut().zip(v_tail) {
                    *e -= f * vj;
                }
            }
        }
        row[i] = norm;
        row[t0..].fill(0.0);
    }
}

/// A pre-array of `K` rows held by columns, each an `SVector<f64, K>`, in a
/// buffer allocated once: [`lower_triangularise`] with the row operations of
/// each reflection done on whole columns of fixed size, which the compiler
/// unrolls and vectorises (the row-major loops over run-time slices cost
/// several times more on the pendulum's 2 × 6 pre-array). The arithmetic is
/// that of [`lower_triangularise`], operation for operation, so for finite
/// input the factor is the same to the bit (tested), apart from the sign of a
/// zero entry. (With non-finite input both give a non-finite diagonal; this one
/// may also write NaN above it, which the filters' checks report alike.)
#[derive(Debug, Clone)]
pub(crate) struct Columns<const K: usize> {
    cols: Vec<SVector<f64, K>>,
    len: usize,
}

impl<const K: usize> Columns<K> {
    /// Room for up to `capacity` columns.
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            cols: vec![SVector::zeros(); capacity],
            len: 0,
        }
    }

    /// Starts a pre-array of `len` columns (each then set by [`Self::set`]
    /// or [`Self::set_block`]; a column not set is left as it was).
    ///
    /// # Panics
    /// If `len` exceeds the capacity or is below `K` (a programming error).
    #[inline]
    pub(crate) fn start(&mut self, len: usize) {
        assert!(
            (K..=self.cols.len()).contains(&len),
            "Columns: {len} columns for {K} rows, capacity {}",
            self.cols.len()
        );
        self.len = len;
    }

    /// Column `c` ← `v·scale`.
    #[inline]
    pub(crate) fn set(&mut self, c: usize, v: &SVector<f64, K>, scale: f64) {
        self.cols[c] = v * scale;
    }

    /// Columns `c0 … c0 + C − 1` ← those of `m`.
    #[inline]
    pub(crate) fn set_block<const C: usize>(&mut self, c0: usize, m: &SMatrix<f64, K, C>) {
        for j in 0..C {
            self.cols[c0 + j] = m.column(j).into_owned();
        }
    }

    /// Lower-triangularises the pre-array in place, as [`lower_triangularise`]
    /// does, and returns its leading `K × K` block `L` (`L·Lᵀ = A·Aᵀ`).
    #[inline]
    pub(crate) fn triangularise(&mut self) -> SMatrix<f64, K, K> {
        let a = &mut self.cols[..self.len];
        for i in 0..K {
            let x0 = a[i][i];
            let sigma = column_sum(&a[i + 1..], 0.0, |col| col[i] * col[i]);
            let tail = if SIGMA_SAFE.contains(&sigma) || sigma.is_nan() {
                f64::NAN
            } else {
                a[i + 1..].iter().fold(0.0f64, |m, col| m.max(col[i].abs()))
            };
            let (x0, sigma, k) = if !tail.is_finite() || !x0.is_finite() {
                (x0, sigma, 0)
            } else {
                // As in `lower_triangularise`: row i rescaled by a power of two.
                if tail == 0.0 {
                    if x0 < 0.0 {
                        for e in a[i].iter_mut().skip(i) {
                            *e = -*e;
                        }
                    }
                    continue;
                }
                let k = rescale(tail.max(x0.abs()));
                for col in a[i + 1..].iter_mut() {
                    col[i] = times_pow2(col[i], k);
                }
                let sigma = column_sum(&a[i + 1..], 0.0, |col| col[i] * col[i]);
                if sigma < *SIGMA_SAFE.start() {
                    for col in a[i + 1..].iter_mut() {
                        col[i] = 0.0;
                    }
                    if x0 < 0.0 {
                        for e in a[i].iter_mut().skip(i) {
                            *e = -*e;
                        }
                    }
                    continue;
                }
                (times_pow2(x0, k), sigma, k)
            };
            if i + 1 == K {
                // The last row: nothing below it to reflect (the update below
                // would subtract zeros), only its norm.
                let norm = tail_norm(x0, sigma);
                a[i][i] = if k == 0 { norm } else { times_pow2(norm, -k) };
                for col in a[i + 1..].iter_mut() {
                    col[i] = 0.0;
                }
                continue;
            }
            let (norm, v0, beta) = reflector(x0, sigma);
            let norm = if k == 0 { norm } else { times_pow2(norm, -k) };
            // Row r's dot product with v, for every row at once: a[r][i]·v0
            // plus the tail summed left to right (rows ≤ i are not used).
            let tail = column_sum(&a[i + 1..], SVector::<f64, K>::zeros(), |col| col * col[i]);
            // f_r = β·(row r · v) for the rows below i; 0 for the others, which
            // the reflection leaves as they are (their entries from column i on
            // are zeros, and row i is set below).
            let mut f = (a[i] * v0 + tail) * beta;
            for fr in f.iter_mut().take(i + 1) {
                *fr = 0.0;
            }
            let (head, rest) = a[i..].split_at_mut(1);
            let head = &mut head[0];
            *head -= f * v0;
            head[i] = norm;
            for col in rest.iter_mut() {
                let vj = col[i];
                *col -= f * vj;
                col[i] = 0.0;
            }
        }
        SMatrix::<f64, K, K>::from_fn(|r, c| a[c][r])
    }
}

/// `Σ term(c)` over `cols` in [`dot`]'s order (no terms skipped): the
/// term at position `p` to partial sum `p mod 4`, the four added
/// `(s₀ + s₁) + (s₂ + s₃)`; for a scalar or, with every row at once, a
/// column vector.
#[inline]
fn column_sum<T, C>(cols: &[C], zero: T, term: impl Fn(&C) -> T) -> T
where
    T: Copy + std::ops::Add<Output = T> + std::ops::AddAssign,
{
    let full = cols.len() / 4 * 4;
    let mut s = [zero; 4];
    for group in cols[..full].chunks_exact(4) {
        for l in 0..4 {
            s[l] += term(&group[l]);
        }
    }
    for (l, c) in cols[full..].iter().enumerate() {
        s[l] += term(c);
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// A pre-array workspace: a row-major buffer allocated once, filled block by
/// block, lower-triangularised in place ([`lower_triangularise`]), and read back
/// block by block into fixed-size matrices.
#[derive(Debug, Clone)]
pub(crate) struct Tria {
    buf: Vec<f64>,
    rows: usize,
    cols: usize,
}

impl Tria {
    /// A workspace for pre-arrays of up to `capacity` entries.
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            buf: vec![0.0; capacity],
            rows: 0,
            cols: 0,
        }
    }

    /// Starts a `rows × cols` pre-array of zeros.
    ///
    /// # Panics
    /// If it does not fit the capacity (a programming error).
    pub(crate) fn start(&mut self, rows: usize, cols: usize) {
        assert!(rows * cols <= self.buf.len(), "Tria capacity exceeded");
        self.rows = rows;
        self.cols = cols;
        self.buf[..rows * cols].fill(0.0);
    }

    /// Writes `m` with its top-left entry at `(r0, c0)`.
    pub(crate) fn put<const R: usize, const C: usize>(
        &mut self,
        r0: usize,
        c0: usize,
        m: &SMatrix<f64, R, C>,
    ) {
        debug_assert!(r0 + R <= self.rows && c0 + C <= self.cols);
        for i in 0..R {
            let base = (r0 + i) * self.cols + c0;
            for j in 0..C {
                self.buf[base + j] = m[(i, j)];
            }
        }
    }

    /// Writes `scale·v` as column `c` from row `r0` down.
    pub(crate) fn put_column<const R: usize>(
        &mut self,
        r0: usize,
        c: usize,
        v: &SVector<f64, R>,
        scale: f64,
    ) {
        debug_assert!(r0 + R <= self.rows && c < self.cols);
        for i in 0..R {
            self.buf[(r0 + i) * self.cols + c] = v[i] * scale;
        }
    }

    /// Lower-triangularises the pre-array.
    pub(crate) fn triangularise(&mut self) {
        lower_triangularise(&mut self.buf, self.rows, self.cols);
    }

    /// [`lower_triangularise_led`] with `lead` leading rows.
    pub(crate) fn triangularise_led(&mut self, lead: usize) {
        lower_triangularise_led(&mut self.buf, self.rows, self.cols, lead);
    }

    /// The `R × C` block at `(r0, c0)`.
    pub(crate) fn block<const R: usize, const C: usize>(
        &self,
        r0: usize,
        c0: usize,
    ) -> SMatrix<f64, R, C> {
        debug_assert!(r0 + R <= self.rows && c0 + C <= self.cols);
        SMatrix::<f64, R, C>::from_fn(|i, j| self.buf[(r0 + i) * self.cols + c0 + j])
    }
}

/// The lower-triangular square root of `R` with the missing components' rows
/// and columns those of the identity: `r_sqrt` (of the full `R`) when every
/// component is present, else the Cholesky factor of `r_masked` (`R` masked
/// as [`crate::mask_measurement`] does), whose missing rows and columns are
/// exactly those of the identity.
#[inline]
pub(crate) fn masked_r_sqrt<const M: usize>(
    present: &[bool; M],
    r_masked: &SMatrix<f64, M, M>,
    r_sqrt: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, M, M>, EstimatorError> {
    if all_present(present) {
        return Ok(*r_sqrt);
    }
    Cholesky::new(*r_masked)
        .map(Cholesky::unpack)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "measurement noise R (present components)",
        })
}

/// Checks a lower-triangular factor: finite, with a positive diagonal (so
/// `S·Sᵀ` is positive definite); `what` names it in the error.
#[inline]
pub(crate) fn check_triangular<const K: usize>(
    stage: Stage,
    s: &SMatrix<f64, K, K>,
    what: &'static str,
) -> Result<(), EstimatorError> {
    if !s.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite { stage, what });
    }
    if !(0..K).all(|i| s[(i, i)] > 0.0) {
        return Err(EstimatorError::NotPositiveDefinite { stage, what });
    }
    Ok(())
}

/// The checks after a square-root step: `x` finite and the covariance factor
/// `S` finite with a non-negative diagonal.
#[inline]
pub(crate) fn check_factor<const N: usize>(
    stage: Stage,
    x: &SVector<f64, N>,
    s: &SMatrix<f64, N, N>,
) -> Result<(), EstimatorError> {
    if !x.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "state",
        });
    }
    if !s.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFinite {
            stage,
            what: "covariance factor S",
        });
    }
    // A zero on the diagonal is a singular covariance, certain in some
    // direction: what a model with no process noise converges to where its
    // flow contracts (Lorenz-63's stable direction). Only a negative or
    // missing one is an error; the NEES is then undefined (NaN).
    if !(0..N).all(|i| s[(i, i)] >= 0.0) {
        return Err(EstimatorError::NotPositiveDefinite {
            stage,
            what: "covariance factor S",
        });
    }
    Ok(())
}

/// The lower Cholesky factor of the prior `P₀` and the square roots of `Q`
/// (any `√Q` with `√Q·√Qᵀ = Q`; `Q` may be singular) and `R` (lower
/// triangular; `R` is positive definite), after [`crate::check_start`].
#[allow(clippy::type_complexity)]
pub(crate) fn start_factors<const N: usize, const M: usize>(
    x0: &SVector<f64, N>,
    p0: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, N>, SMatrix<f64, M, M>), EstimatorError> {
    crate::check_start(x0, p0, q, r)?;
    let s0 = Cholesky::new(*p0)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage: Stage::Init,
            what: "prior covariance",
        })?
        .unpack();
    let q_sqrt = crate::ensemble::sqrt_psd(q).ok_or(EstimatorError::NotPositiveDefinite {
        stage: Stage::Init,
        what: "process noise Q (no square root)",
    })?;
    let r_sqrt = Cholesky::new(*r)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage: Stage::Init,
            what: "measurement noise R",
        })?
        .unpack();
    Ok((s0, q_sqrt, r_sqrt))
}

/// The end of an array-form measurement update (`sr-ckf`, `sr-ekf`): once
/// `work`'s pre-array [[√R, ·], [·, ·]] of `M + N` rows is triangularised, its
/// blocks are S_y (`M × M`, top left), the gain factor K̄ (`N × M`, below it)
/// and S⁺ (`N × N`, bottom right), and x⁺ = x + K̄·S_y⁻¹·ν. Returns (x⁺, S⁺)
/// and the innovation (ν, S_y·S_yᵀ), or the typed error of a factor that is
/// not positive definite or not finite.
pub(crate) fn array_update<const N: usize, const M: usize>(
    work: &Tria,
    x: &SVector<f64, N>,
    nu: SVector<f64, M>,
    present: &[bool; M],
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>, crate::Innovation<M>), EstimatorError> {
    let s_y = work.block::<M, M>(0, 0);
    check_triangular(Stage::Update, &s_y, "innovation covariance S")?;
    let gain = work.block::<N, M>(M, 0);
    let s_post = work.block::<N, N>(M, M);
    let w = s_y
        .solve_lower_triangular(&nu)
        .ok_or(EstimatorError::NotPositiveDefinite {
            stage: Stage::Update,
            what: "innovation covariance S",
        })?;
    let x_post = x + gain * w;
    check_factor(Stage::Update, &x_post, &s_post)?;
    let innovation = crate::Innovation {
        nu,
        s: s_y * s_y.transpose(),
        present: *present,
    };
    Ok((x_post, s_post, innovation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn triangularisation_keeps_a_at_and_is_lower_with_a_non_negative_diagonal() {
        // 3 × 7, a negative leading entry and a row that is already reduced.
        let a: [f64; 21] = [
            -1.0, 2.0, 0.5, 0.0, 3.0, -1.0, 0.2, //
            0.3, -0.7, 1.1, 2.0, 0.0, 0.4, -0.9, //
            2.0, 0.1, -0.3, 0.8, 1.5, -2.0, 0.6,
        ];
        let aat = |m: &[f64]| {
            Matrix3::from_fn(|i, j| (0..7).map(|k| m[i * 7 + k] * m[j * 7 + k]).sum::<f64>())
        };
        let before = aat(&a);
        let mut b = a;
        lower_triangularise(&mut b, 3, 7);
        let after = aat(&b);
        assert!((after - before).abs().max() < 1e-13, "{after} vs {before}");
        for i in 0..3 {
            assert!(b[i * 7 + i] >= 0.0);
            for j in i + 1..7 {
                assert_eq!(b[i * 7 + j], 0.0);
            }
        }
        // It is the Cholesky factor of A·Aᵀ.
        let l = Cholesky::new(before).unwrap().unpack();
        let got = Matrix3::from_fn(|i, j| b[i * 7 + j]);
        assert!((got - l).abs().max() < 1e-13);
    }

    #[test]
    fn rank_one_update_and_downdate_are_exact_inverses() {
        let l = Matrix3::new(2.0, 0.0, 0.0, 0.5, 1.5, 0.0, -0.3, 0.2, 1.0);
        let v = Vector3::new(0.4, -1.0, 0.7);
        let mut s = l;
        cholesky_rank_one(&mut s, &v, RankOne::Update, Stage::Predict, "t").unwrap();
        let want = l * l.transpose() + v * v.transpose();
        assert!((s * s.transpose() - want).abs().max() < 1e-13);
        assert!((s - Cholesky::new(want).unwrap().unpack()).abs().max() < 1e-13);
        cholesky_rank_one(&mut s, &v, RankOne::Downdate, Stage::Predict, "t").unwrap();
        assert!((s - l).abs().max() < 1e-13);
    }

    /// A zero component of `v` is the identity rotation for its column, with
    /// no branch of its own in the update: the column and the rest of `v` are
    /// left as they were, also on a zero diagonal entry (where `s_kk / r`
    /// would be 0/0), and the downdate leaves such a column alone too.
    #[test]
    fn a_zero_component_rotates_by_the_identity_even_on_a_zero_diagonal() {
        // Column 0 of `l` is zero: S·Sᵀ is singular, as a covariance with
        // one direction known exactly is.
        let l = Matrix3::new(0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.2, 1.0);
        let v = Vector3::new(0.0, -1.0, 0.7);
        for kind in [RankOne::Update, RankOne::Downdate] {
            let mut s = l;
            let small = v * 0.1;
            cholesky_rank_one(&mut s, &small, kind, Stage::Predict, "t").unwrap();
            assert!(s.iter().all(|e| e.is_finite()), "{kind:?}: {s}");
            assert_eq!(s.column(0), l.column(0), "{kind:?}: column 0 moved");
            let sign = if kind == RankOne::Update { 1.0 } else { -1.0 };
            let want = l * l.transpose() + small * small.transpose() * sign;
            assert!(
                (s * s.transpose() - want).abs().max() < 1e-13,
                "{kind:?}: {s}"
            );
        }
        // A zero component on a positive diagonal: the update's rotation is
        // computed (c = s_kk/s_kk = 1, σ = 0) and changes nothing, also at
        // scales where s_kk² underflows or overflows (r by `hypot`).
        for scale in [1.0, 1e-200, 1e200] {
            let l = Matrix3::new(2.0, 0.0, 0.0, 0.5, 1.5, 0.0, -0.3, 0.2, 1.0) * scale;
            let v = v * scale;
            let mut s = l;
            cholesky_rank_one(&mut s, &v, RankOne::Update, Stage::Predict, "t").unwrap();
            assert_eq!(s.column(0), l.column(0), "scale {scale:e}");
            let (ls, ss, vs) = (l / scale, s / scale, v / scale);
            let want = ls * ls.transpose() + vs * vs.transpose();
            assert!(
                (ss * ss.transpose() - want).abs().max() < 1e-13,
                "scale {scale:e}: {s}"
            );
        }
    }

    /// [`Columns::triangularise`] computes what [`lower_triangularise`] does,
    /// to the bit (`==`, which counts −0 and +0 equal), on random pre-arrays of
    /// the filters' shapes and on ones with zero and negative leading entries.
    #[test]
    fn the_column_triangularisation_is_the_row_one_to_the_bit() {
        fn check<const K: usize>(cols: usize, seed: u64) {
            // A small LCG: deterministic, no dependency.
            let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut next = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 / (1u64 << 53) as f64) * 4.0 - 2.0
            };
            let mut rows = vec![0.0; K * cols];
            for v in rows.iter_mut() {
                *v = next();
            }
            // Some exact zeros and a row already reduced, as Q's factor gives.
            if seed.is_multiple_of(3) {
                rows[cols - 1] = 0.0;
                for v in rows[K * cols - cols + K..].iter_mut() {
                    *v = 0.0;
                }
                rows[(K - 1) * cols + K - 1] = -rows[(K - 1) * cols + K - 1].abs();
            }
            let mut work = Columns::<K>::with_capacity(cols + 1);
            work.start(cols);
            for c in 0..cols {
                let col = SVector::<f64, K>::from_fn(|r, _| rows[r * cols + c]);
                work.set(c, &col, 1.0);
            }
            let got = work.triangularise();
            lower_triangularise(&mut rows, K, cols);
            for r in 0..K {
                for c in 0..K {
                    assert_eq!(
                        got[(r, c)],
                        rows[r * cols + c],
                        "{K} × {cols}, seed {seed}: entry ({r}, {c})"
                    );
                }
            }
        }
        // [L | 0] with L lower triangular and a negative diagonal: every row's
        // tail is zero (σ = 0), so each row only has its sign flipped.
        fn reduced<const K: usize>(cols: usize) {
            let mut rows = vec![0.0; K * cols];
            for r in 0..K {
                for c in 0..=r {
                    rows[r * cols + c] = if r == c {
                        -1.5 - r as f64
                    } else {
                        0.25 * (r + c) as f64
                    };
                }
            }
            let mut work = Columns::<K>::with_capacity(cols);
            work.start(cols);
            for c in 0..cols {
                work.set(
                    c,
                    &SVector::<f64, K>::from_fn(|r, _| rows[r * cols + c]),
                    1.0,
                );
            }
            let got = work.triangularise();
            lower_triangularise(&mut rows, K, cols);
            for r in 0..K {
                assert!(rows[r * cols + r] > 0.0);
                for c in 0..K {
                    assert_eq!(
                        got[(r, c)],
                        rows[r * cols + c],
                        "[L | 0] {K} × {cols}: ({r}, {c})"
                    );
                }
            }
        }
        reduced::<2>(6);
        reduced::<3>(9);
        reduced::<4>(7);
        for seed in 0..200 {
            check::<1>(5, seed);
            check::<2>(6, seed);
            check::<2>(5, seed);
            check::<3>(9, seed);
            check::<4>(12, seed);
            check::<4>(10, seed);
        }
    }

    /// The update's square root takes `hypot` outside (1e-150, 1e150): at
    /// scales where s² + v² would underflow or overflow it is still exact to
    /// rounding (the product formula alone gives ∞, or subnormal squares that
    /// have lost their digits, here).
    #[test]
    fn rank_one_update_keeps_its_accuracy_at_extreme_scales() {
        for scale in [1e-200, 1e-160, 1e160, 1e200] {
            let l = Matrix3::new(2.0, 0.0, 0.0, 0.5, 1.5, 0.0, -0.3, 0.2, 1.0) * scale;
            let v = Vector3::new(0.4, -1.0, 0.7) * scale;
            let mut s = l;
            cholesky_rank_one(&mut s, &v, RankOne::Update, Stage::Predict, "t").unwrap();
            let want =
                (l / scale) * (l / scale).transpose() + (v / scale) * (v / scale).transpose();
            let got = (s / scale) * (s / scale).transpose();
            assert!(
                (got - want).abs().max() < 1e-13,
                "scale {scale:e}: {got} vs {want}"
            );
        }
    }

    /// A row scaled by `s` scales the same row of the factor (`D·A·Aᵀ·D =
    /// (D·L)(D·L)ᵀ`, still lower triangular with a positive diagonal): at
    /// scales whose squares underflow or overflow, both triangularisations
    /// must still give it, to 1e-12 relative, with no NaN.
    #[test]
    fn a_row_at_an_extreme_scale_is_triangularised_as_at_scale_one() {
        let base: [f64; 15] = [
            1.2, -0.4, 0.3, 0.9, 0.1, //
            0.5, 0.8, -1.1, 0.2, 0.7, //
            -0.3, 0.6, 0.4, -0.5, 1.5,
        ];
        let factor = |a: &[f64; 15], columns: bool| -> SMatrix<f64, 3, 3> {
            if columns {
                let mut c = Columns::<3>::with_capacity(5);
                c.start(5);
                for j in 0..5 {
                    c.set(j, &SVector::<f64, 3>::new(a[j], a[5 + j], a[10 + j]), 1.0);
                }
                c.triangularise()
            } else {
                let mut b = *a;
                lower_triangularise(&mut b, 3, 5);
                SMatrix::<f64, 3, 3>::from_fn(|i, j| b[i * 5 + j])
            }
        };
        for columns in [false, true] {
            let want = factor(&base, columns);
            for row in 0..3 {
                for scale in [1e-170, 1e-200, 1e-300, 1e170, 1e200] {
                    let mut a = base;
                    for v in &mut a[row * 5..row * 5 + 5] {
                        *v *= scale;
                    }
                    let got = factor(&a, columns);
                    for i in 0..3 {
                        for j in 0..3 {
                            let w = if i == row {
                                want[(i, j)] * scale
                            } else {
                                want[(i, j)]
                            };
                            let g = got[(i, j)];
                            assert!(
                                g.is_finite()
                                    && (g - w).abs()
                                        <= 1e-12 * w.abs().max(scale.min(1.0) * 1e-300),
                                "columns {columns}, row {row} × {scale:e}: L[{i},{j}] {g:e} vs {w:e}"
                            );
                        }
                    }
                }
            }
        }
    }

    /// A tail far below its row's diagonal entry (here 1e-200 of it) is
    /// dropped: the factor's row is `[|x0|, 0, …]` and the other rows are
    /// those of the pre-array without it, finite.
    #[test]
    fn a_negligible_tail_is_dropped_not_turned_into_nan() {
        let mut a: [f64; 6] = [-2.0, 1e-200, 0.0, 0.5, 0.7, 0.1];
        lower_triangularise(&mut a, 2, 3);
        assert_eq!(a[0], 2.0);
        assert_eq!((a[1], a[2]), (0.0, 0.0));
        assert!(a.iter().all(|v| v.is_finite()));
        // Row 1: [−0.5 (sign follows the flipped column), √(0.7² + 0.1²), 0].
        assert_eq!(a[3], -0.5);
        assert!((a[4] - (0.49f64 + 0.01).sqrt()).abs() < 1e-15);
    }
}
