//! Which directions of the angular rate ω a set of heads sees. A head measures
//! `v + ω × rᵢ`; with `v` unknown, ω is seen only through `ω × (rᵢ − r₀)`, i.e. through
//! `[dᵢ]×` with `dᵢ = rᵢ − r₀`. A rotation about a direction parallel to every `dᵢ` changes
//! no difference: it is unobservable (it only shifts the origin velocity the filter
//! estimates). The observable subspace is spanned by the eigenvectors of
//! `G = Σ [dᵢ]×ᵀ [dᵢ]×` whose eigenvalues reach the separation threshold squared.

use nalgebra::{Matrix3, Matrix3xX, Vector3};

/// `[r]×`: the matrix with `[r]× w = r × w`.
pub(crate) fn skew(r: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

/// The seen and unseen directions of ω for one set of lever arms.
#[derive(Debug, Clone, PartialEq)]
pub struct Observability {
    /// An orthonormal basis of the observable directions.
    seen: Vec<Vector3<f64>>,
    /// An orthonormal basis of the unobservable directions.
    unseen: Vec<Vector3<f64>>,
}

impl Observability {
    /// The observability of ω from heads at `arms` (vehicle axes, m), a direction counted as
    /// seen when the heads are at least `min_separation_m` apart across it. No head or one
    /// head: nothing is seen.
    pub fn of(arms: &[Vector3<f64>], min_separation_m: f64) -> Self {
        Self::with_rate_sensors(arms, &[], min_separation_m)
    }

    /// [`Observability::of`], with rate sensors (a gyro's unit axis each) seeing their axis
    /// directly, as a head pair far enough apart would.
    pub fn with_rate_sensors(
        arms: &[Vector3<f64>],
        axes: &[Vector3<f64>],
        min_separation_m: f64,
    ) -> Self {
        let mut g = Matrix3::zeros();
        if let Some((r0, rest)) = arms.split_first() {
            for r in rest {
                let s = skew(&(r - r0));
                g += s.transpose() * s;
            }
        }
        let threshold = min_separation_m * min_separation_m;
        for n in axes {
            g += n * n.transpose() * (4.0 * threshold);
        }
        let e = g.symmetric_eigen();
        let (mut seen, mut unseen) = (Vec::new(), Vec::new());
        for i in 0..3 {
            let v = e.eigenvectors.column(i).into_owned();
            if e.eigenvalues[i] >= threshold {
                seen.push(v);
            } else {
                unseen.push(v);
            }
        }
        Observability { seen, unseen }
    }

    /// How many directions are seen (0..=3).
    pub fn rank(&self) -> usize {
        self.seen.len()
    }

    /// The seen directions as the columns of a 3×rank matrix.
    pub(crate) fn basis(&self) -> Matrix3xX<f64> {
        if self.seen.is_empty() {
            // `from_columns` wants at least one column.
            Matrix3xX::zeros(0)
        } else {
            Matrix3xX::from_columns(&self.seen)
        }
    }

    /// The unseen directions.
    pub(crate) fn unseen(&self) -> &[Vector3<f64>] {
        &self.unseen
    }

    /// How much of an unseen rate can leak into component `axis` (0 = x … 2 = z) of ω:
    /// the largest `|nⱼ|` over the unseen directions `n` (0 when that component is seen,
    /// 1 when it is wholly unseen).
    pub fn rate_leak(&self, axis: usize) -> f64 {
        self.unseen
            .iter()
            .map(|n| n[axis].abs())
            .fold(0.0, f64::max)
    }

    /// How much (m, per rad/s) an unseen rate can leak into each component of the velocity
    /// at `p`, given the lever arm `r_head` of any of the heads: an unseen `λn` shifts the
    /// estimated origin velocity by `λ n × r_head` (the same for every head), so the velocity
    /// at `p` is off by `λ n × (r_head − p)`.
    pub fn point_leak(&self, r_head: &Vector3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
        let d = r_head - p;
        self.unseen.iter().fold(Vector3::zeros(), |acc, n| {
            acc.zip_map(&n.cross(&d), |a, b| a.max(b.abs()))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_heads_along_x_see_pitch_and_yaw_not_roll() {
        // Heads 2.8 m apart on X: d = (2.8, 0, 0); [d]×ᵀ[d]× = 2.8²(I − x̂x̂ᵀ), so the
        // eigenvalues are 7.84, 7.84, 0 exactly (to rounding, 1e-12).
        let o = Observability::of(&[Vector3::new(2.8, 0.0, 0.0), Vector3::zeros()], 0.3);
        assert_eq!(o.rank(), 2);
        assert!(o.rate_leak(0) > 1.0 - 1e-12);
        assert!(o.rate_leak(1) < 1e-12 && o.rate_leak(2) < 1e-12);
        // The velocity along X anywhere on the X axis does not depend on the roll rate; its
        // vertical velocity off the axis does.
        let leak = o.point_leak(&Vector3::zeros(), &Vector3::new(1.0, 0.5, 0.0));
        assert!(
            leak.x < 1e-12 && leak.y < 1e-12 && (leak.z - 0.5).abs() < 1e-12,
            "{leak}"
        );
    }

    #[test]
    fn three_non_collinear_heads_see_everything_and_one_head_nothing() {
        let three = [
            Vector3::new(2.8, -0.4, 0.0),
            Vector3::new(0.0, 0.4, 0.0),
            Vector3::new(0.0, -0.4, 0.0),
        ];
        let o = Observability::of(&three, 0.3);
        assert_eq!(o.rank(), 3);
        assert!((0..3).all(|j| o.rate_leak(j) == 0.0));
        let one = Observability::of(&three[..1], 0.3);
        assert_eq!(one.rank(), 0);
        assert!((0..3).all(|j| one.rate_leak(j) > 1.0 - 1e-12));
        // Heads closer than the threshold see nothing.
        let close = Observability::of(&[Vector3::zeros(), Vector3::new(0.1, 0.0, 0.0)], 0.3);
        assert_eq!(close.rank(), 0);
    }
}
