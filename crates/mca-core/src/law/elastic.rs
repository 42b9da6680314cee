//! The many-body elastic pair law of simply deformable elements.
//!
//! Source: the MCA formalism of Psakhie, Shilko, Smolin et al. (2013–2015),
//! as reconstructed in spec §1.6–1.7 (F9, F11, F12).
//!
//! Each side of a pair follows the hypoelastic law
//! `Δσ_ij = 2 G_i Δε_ij + D_i Δσ^i_mean`, `Δτ_ij = 2 G_i Δγ_ij`,
//! with `D = 1 − 2G/(3K)`. The increment of the centre distance Δr (and of the
//! tangential slip Δl) is split between the two elements so that the
//! geometry is compatible, `q_ij Δε_ij + q_ji Δε_ji = Δr`, and the two sides'
//! stresses are equal after the step ("equality of pair forces").

use glam::DVec3;

/// Parameters of the two sides of a pair, combined once per pair.
#[derive(Clone, Copy, Debug)]
pub struct SideParams {
    /// Shear modulus of element i, G_i [Pa].
    pub g_i: f64,
    /// Shear modulus of element j, G_j [Pa].
    pub g_j: f64,
    /// Many-body coefficient of element i, D_i [-].
    pub d_i: f64,
    /// Many-body coefficient of element j, D_j [-].
    pub d_j: f64,
    /// q⁰_ij [m].
    pub q_i: f64,
    /// q⁰_ji [m].
    pub q_j: f64,
    /// 1 / (G_i q_j + G_j q_i), precomputed [1/(Pa·m)].
    pub inv_den: f64,
}

impl SideParams {
    /// Parameters of a pair, computing the split denominator.
    pub fn new(g_i: f64, g_j: f64, d_i: f64, d_j: f64, q_i: f64, q_j: f64) -> SideParams {
        SideParams {
            g_i,
            g_j,
            d_i,
            d_j,
            q_i,
            q_j,
            inv_den: 1.0 / (g_i * q_j + g_j * q_i),
        }
    }
}

/// Result of the normal split (F11).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalSplit {
    /// Δε_ij, central strain increment of element i.
    pub de_i: f64,
    /// Δε_ji, central strain increment of element j.
    pub de_j: f64,
    /// The common normal stress of both sides after the increment [Pa].
    pub sigma: f64,
}

/// Split the normal increment Δr between the two elements (F11).
///
/// `s_i`, `s_j` are the side stresses before the step; `dm_i`, `dm_j` the
/// mean-stress increments of the two elements.
#[inline(always)]
pub fn normal_split(
    s_i: f64,
    s_j: f64,
    dr: f64,
    dm_i: f64,
    dm_j: f64,
    p: &SideParams,
) -> NormalSplit {
    let x = (s_j - s_i) + p.d_j * dm_j - p.d_i * dm_i;
    let de_i = (p.g_j * dr + 0.5 * p.q_j * x) * p.inv_den;
    let de_j = (p.g_i * dr - 0.5 * p.q_i * x) * p.inv_den;
    let sigma = s_i + 2.0 * p.g_i * de_i + p.d_i * dm_i;
    NormalSplit { de_i, de_j, sigma }
}

/// Split the tangential slip increment Δl between the two elements (F12) and
/// return the two sides' new tangential stresses.
#[inline(always)]
pub fn tangential_split(t_i: DVec3, t_j: DVec3, dl: DVec3, p: &SideParams) -> (DVec3, DVec3) {
    let dg_i = (p.g_j * dl + 0.5 * p.q_j * (t_j - t_i)) * p.inv_den;
    let dg_j = (p.g_i * dl + 0.5 * p.q_i * (t_i - t_j)) * p.inv_den;
    (t_i + 2.0 * p.g_i * dg_i, t_j + 2.0 * p.g_j * dg_j)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(gi: f64, gj: f64, qi: f64, qj: f64) -> SideParams {
        SideParams::new(gi, gj, 0.5, 0.3, qi, qj)
    }

    #[test]
    fn normal_split_is_compatible_and_equalizes_sides() {
        let p = params(10e9, 25e9, 0.4e-3, 0.7e-3);
        let (s_i, s_j, dr, dm_i, dm_j) = (3e6, -1e6, 2e-7, 4e5, -2e5);
        let r = normal_split(s_i, s_j, dr, dm_i, dm_j, &p);
        assert!((p.q_i * r.de_i + p.q_j * r.de_j - dr).abs() < 1e-22);
        let side_j = s_j + 2.0 * p.g_j * r.de_j + p.d_j * dm_j;
        assert!((r.sigma - side_j).abs() < 1e-6);
    }

    #[test]
    fn identical_elements_take_the_average_strain() {
        let p = SideParams::new(10e9, 10e9, 0.4, 0.4, 0.5e-3, 0.5e-3);
        let r = normal_split(0.0, 0.0, 1e-7, 0.0, 0.0, &p);
        assert!((r.de_i - 1e-7 / 1e-3).abs() < 1e-18);
        assert!((r.sigma - 2.0 * 10e9 * 1e-4).abs() < 1e-6);
    }

    #[test]
    fn tangential_split_is_compatible_and_equalizes_sides() {
        let p = params(10e9, 25e9, 0.4e-3, 0.7e-3);
        let (t_i, t_j) = (DVec3::new(1e6, 0.0, 0.0), DVec3::new(0.0, 2e6, 0.0));
        let dl = DVec3::new(1e-8, -3e-8, 0.0);
        let (a, b) = tangential_split(t_i, t_j, dl, &p);
        assert!((a - b).length() < 1e-6);
        let dg_i = (a - t_i) / (2.0 * p.g_i);
        let dg_j = (b - t_j) / (2.0 * p.g_j);
        assert!((p.q_i * dg_i + p.q_j * dg_j - dl).length() < 1e-20);
    }
}
