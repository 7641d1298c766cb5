//! Geometry drawn in the 2D views.
//!
//! A covariance ellipse is drawn as one circle of radius 2, logged once
//! (static), and a transform per step that maps it onto the step's 2σ
//! ellipse: `x + L·c` with `L` the Cholesky factor of the covariance and `c`
//! on the circle (the ellipse `{x + 2·L·[cos φ, sin φ]}`). That is 48 bytes a
//! step instead of 37 vertices (296 bytes), and the same picture.

/// Vertices of the sampled circle the ellipses are drawn from.
pub const ELLIPSE_VERTICES: usize = 36;

/// The closed circle of radius 2 (`ELLIPSE_VERTICES + 1` points, the first
/// repeated at the end) that [`ellipse_transform`] maps onto a 2σ ellipse.
pub fn two_sigma_circle() -> Vec<[f32; 2]> {
    (0..=ELLIPSE_VERTICES)
        .map(|i| {
            let phi = std::f64::consts::TAU * i as f64 / ELLIPSE_VERTICES as f64;
            [(2.0 * phi.cos()) as f32, (2.0 * phi.sin()) as f32]
        })
        .collect()
}

/// The transform `p ↦ (x, y) + L·p` of the covariance `[[a, b], [b, c]]`
/// around `(x, y)`: its translation and its 3×3 matrix, column-major, with
/// `L = [[l11, 0], [l21, l22]]` the Cholesky factor. A covariance that is not
/// positive definite has no ellipse: the matrix is zero (the circle collapses
/// onto the point).
pub fn ellipse_transform(x: f64, y: f64, a: f64, b: f64, c: f64) -> ([f32; 3], [f32; 9]) {
    let positive_definite = a > 0.0 && a * c - b * b > 0.0;
    let m = if positive_definite {
        let l11 = a.sqrt();
        let l21 = b / l11;
        let l22 = (c - l21 * l21).sqrt();
        [l11, l21, 0.0, 0.0, l22, 0.0, 0.0, 0.0, 1.0].map(|v| v as f32)
    } else {
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    };
    ([x as f32, y as f32, 0.0], m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each mapped vertex `q = x + L·c` of the circle lies on the 2σ ellipse:
    /// `(q − x)ᵀ P⁻¹ (q − x) = 4`, and the vertices span the ellipse's extent
    /// along each axis (`x ± 2·√P₁₁`).
    #[test]
    fn the_transformed_circle_is_the_two_sigma_ellipse() {
        let (x, y, a, b, c) = (0.3, -1.2, 0.04, -0.012, 0.25);
        let (t, m) = ellipse_transform(x, y, a, b, c);
        let det = a * c - b * b;
        let mut xmax = f64::MIN;
        for p in two_sigma_circle() {
            let (u, v) = (p[0] as f64, p[1] as f64);
            let q = [
                t[0] as f64 + m[0] as f64 * u + m[3] as f64 * v,
                t[1] as f64 + m[1] as f64 * u + m[4] as f64 * v,
            ];
            let (dx, dy) = (q[0] - x, q[1] - y);
            let mahalanobis = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
            assert!((mahalanobis - 4.0).abs() < 1e-5, "{mahalanobis}");
            xmax = xmax.max(q[0]);
        }
        assert!((xmax - (x + 2.0 * a.sqrt())).abs() < 1e-6, "{xmax}");
    }

    #[test]
    fn a_covariance_that_is_not_positive_definite_collapses() {
        let (_, m) = ellipse_transform(0.0, 0.0, 1.0, 2.0, 1.0);
        assert_eq!(&m[..8], &[0.0; 8]);
    }
}
