//! Geometry drawn in the 2D views.

/// Vertices of a sampled covariance ellipse.
pub const ELLIPSE_VERTICES: usize = 36;

/// A sampled 2σ ellipse of the covariance `[[a, b], [b, c]]` around `(x, y)`:
/// `x + 2·L·[cos φ, sin φ]` with `L` the Cholesky factor.
pub fn ellipse(x: f64, y: f64, a: f64, b: f64, c: f64) -> Vec<[f32; 2]> {
    let positive_definite = a > 0.0 && a * c - b * b > 0.0;
    if !positive_definite {
        return Vec::new();
    }
    let l11 = a.sqrt();
    let l21 = b / l11;
    let l22 = (c - l21 * l21).sqrt();
    (0..=ELLIPSE_VERTICES)
        .map(|i| {
            let phi = std::f64::consts::TAU * i as f64 / ELLIPSE_VERTICES as f64;
            let (u, v) = (2.0 * phi.cos(), 2.0 * phi.sin());
            [(x + l11 * u) as f32, (y + l21 * u + l22 * v) as f32]
        })
        .collect()
}
