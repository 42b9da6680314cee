//! Small linear-algebra helpers: the symmetric stress tensor and rotations.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A symmetric second-order tensor in Voigt order `[xx, yy, zz, yz, xz, xy]`.
///
/// Stresses are tension-positive, in Pa.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sym(pub [f64; 6]);

impl Sym {
    /// The zero tensor.
    pub const ZERO: Sym = Sym([0.0; 6]);

    /// `s · I`.
    pub fn iso(s: f64) -> Sym {
        Sym([s, s, s, 0.0, 0.0, 0.0])
    }

    /// The symmetric part of `a ⊗ b`.
    #[inline(always)]
    pub fn sym_outer(a: DVec3, b: DVec3) -> Sym {
        Sym([
            a.x * b.x,
            a.y * b.y,
            a.z * b.z,
            0.5 * (a.y * b.z + a.z * b.y),
            0.5 * (a.x * b.z + a.z * b.x),
            0.5 * (a.x * b.y + a.y * b.x),
        ])
    }

    /// Trace.
    #[inline(always)]
    pub fn trace(&self) -> f64 {
        self.0[0] + self.0[1] + self.0[2]
    }

    /// Mean (hydrostatic) part, `tr/3`.
    #[inline(always)]
    pub fn mean(&self) -> f64 {
        self.trace() / 3.0
    }

    /// Deviator `s = σ − σ_mean I`.
    #[inline]
    pub fn deviator(&self) -> Sym {
        let m = self.mean();
        let a = self.0;
        Sym([a[0] - m, a[1] - m, a[2] - m, a[3], a[4], a[5]])
    }

    /// `s : s` counting the off-diagonal terms twice.
    #[inline]
    pub fn ddot_self(&self) -> f64 {
        let a = self.0;
        a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + 2.0 * (a[3] * a[3] + a[4] * a[4] + a[5] * a[5])
    }

    /// Stress intensity (von Mises equivalent stress) `√(3/2 s:s)`.
    #[inline]
    pub fn von_mises(&self) -> f64 {
        (1.5 * self.deviator().ddot_self()).sqrt()
    }

    /// `σ · v`.
    #[inline(always)]
    pub fn dot(&self, v: DVec3) -> DVec3 {
        let a = self.0;
        DVec3::new(
            a[0] * v.x + a[5] * v.y + a[4] * v.z,
            a[5] * v.x + a[1] * v.y + a[3] * v.z,
            a[4] * v.x + a[3] * v.y + a[2] * v.z,
        )
    }

    /// Row-major 3×3 components, as ParaView reads a 9-component tensor.
    pub fn to_row_major(&self) -> [f64; 9] {
        let a = self.0;
        [a[0], a[5], a[4], a[5], a[1], a[3], a[4], a[3], a[2]]
    }

    /// Scale by a number.
    #[inline(always)]
    pub fn scale(&self, s: f64) -> Sym {
        let a = self.0;
        Sym([a[0] * s, a[1] * s, a[2] * s, a[3] * s, a[4] * s, a[5] * s])
    }

    /// Component-wise sum.
    #[inline(always)]
    pub fn add(&self, o: &Sym) -> Sym {
        let (a, b) = (self.0, o.0);
        Sym([
            a[0] + b[0],
            a[1] + b[1],
            a[2] + b[2],
            a[3] + b[3],
            a[4] + b[4],
            a[5] + b[5],
        ])
    }

    /// Eigenvalues in ascending order (closed form for symmetric 3×3).
    pub fn eigenvalues(&self) -> [f64; 3] {
        let a = self.0;
        let p1 = a[3] * a[3] + a[4] * a[4] + a[5] * a[5];
        if p1 <= 1e-300 * (a[0].abs() + a[1].abs() + a[2].abs()).max(1e-300) {
            let mut e = [a[0], a[1], a[2]];
            e.sort_by(|x, y| x.total_cmp(y));
            return e;
        }
        let q = self.mean();
        let p2 = (a[0] - q).powi(2) + (a[1] - q).powi(2) + (a[2] - q).powi(2) + 2.0 * p1;
        let p = (p2 / 6.0).sqrt();
        let b = self.deviator().scale(1.0 / p).0;
        let det = b[0] * (b[1] * b[2] - b[3] * b[3]) - b[5] * (b[5] * b[2] - b[3] * b[4])
            + b[4] * (b[5] * b[3] - b[1] * b[4]);
        let r = (det / 2.0).clamp(-1.0, 1.0);
        let phi = r.acos() / 3.0;
        let e1 = q + 2.0 * p * phi.cos();
        let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
        let e2 = 3.0 * q - e1 - e3;
        [e3, e2, e1]
    }

    /// Largest absolute component.
    pub fn max_abs(&self) -> f64 {
        self.0.iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }
}

/// Rotate a vector `t` lying in the plane normal to `n_old` so that it lies in
/// the plane normal to `n_new`, by the smallest rotation taking `n_old` to
/// `n_new` (Rodrigues' formula written without trigonometric functions:
/// with `k = n_old × n_new` and `c = n_old · n_new`,
/// `R t = c t + k × t + (k · t) k / (1 + c)`).
#[inline(always)]
pub fn rotate_between(t: DVec3, n_old: DVec3, n_new: DVec3) -> DVec3 {
    let k = n_old.cross(n_new);
    let c = n_old.dot(n_new);
    c * t + k.cross(t) + k * (k.dot(t) / (1.0 + c))
}

/// Rotate `t` (perpendicular to the unit vector `n`) about `n` by the small
/// angle `phi`, to third order in `phi` (the per-step twist is ~1e-6 rad).
#[inline(always)]
pub fn twist_about(t: DVec3, n: DVec3, phi: f64) -> DVec3 {
    let p2 = phi * phi;
    let c = 1.0 - 0.5 * p2;
    let s = phi * (1.0 - p2 / 6.0);
    c * t + s * n.cross(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotate_between_maps_normal_and_keeps_length() {
        let n0 = DVec3::new(1.0, 0.0, 0.0);
        let n1 = DVec3::new(0.8, 0.6, 0.0);
        let t = DVec3::new(0.0, 0.3, 0.4);
        let r = rotate_between(t, n0, n1);
        assert!((r.length() - t.length()).abs() < 1e-15);
        assert!(r.dot(n1).abs() < 1e-15);
        assert!((rotate_between(n0, n0, n1) - n1).length() < 1e-15);
    }

    #[test]
    fn von_mises_of_uniaxial_stress_is_its_magnitude() {
        let s = Sym([-5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((s.von_mises() - 5.0).abs() < 1e-14);
        assert!((s.mean() + 5.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn eigenvalues_of_a_rotated_diagonal_tensor() {
        let s = Sym([1.0, 2.0, 3.0, 0.5, 0.0, 0.0]);
        let e = s.eigenvalues();
        let c = 0.5f64.sqrt();
        assert!((e[0] - 1.0).abs() < 1e-12);
        assert!((e[1] - (2.5 - c)).abs() < 1e-12, "{e:?}");
        assert!((e[2] - (2.5 + c)).abs() < 1e-12);
        assert!((s.trace() - e.iter().sum::<f64>()).abs() < 1e-12);
    }

    #[test]
    fn pure_shear_von_mises_is_sqrt3_tau() {
        let s = Sym([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]);
        assert!((s.von_mises() - 2.0 * 3f64.sqrt()).abs() < 1e-14);
    }
}
