//! Specimens carved from a packing: box, cylinder, disc.
//!
//! A specimen is cut from a periodic lattice block (jittered and closed first,
//! see [`crate::geometry::closure`]) by keeping the elements whose centres lie
//! inside the shape. Bonds across a periodic face are kept only along the
//! axes the specimen is periodic in; the element volumes and contact areas
//! are those of the block, so an element on a free surface lacks its outer
//! neighbours and its fabric Σ q S n⊗n falls short of Ω I. The surface
//! correction then changes the areas of the bonds near free surfaces so
//! that this deficit lies along the free normals (exactly where the lattice
//! allows it, in least squares elsewhere) while closure and the interior
//! elements' F3 are kept; see `surface_correction`.

use crate::geometry::closure::{area_projection, sym_ddot, ElementRows, ProjectionPairs};
use crate::geometry::{
    build_geometry, GeometryError, GeometryReport, Lattice, LatticeBlock, SurfaceReport,
};
use crate::math::Sym;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x
    X,
    /// y
    Y,
    /// z
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// The axis of index 0, 1 or 2.
    pub fn from_index(i: usize) -> Axis {
        [Axis::X, Axis::Y, Axis::Z][i]
    }

    /// Unit vector along the axis.
    pub fn unit(self) -> DVec3 {
        let mut v = DVec3::ZERO;
        v[self.index()] = 1.0;
        v
    }
}

/// The shape of a specimen, centred on the origin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A rectangular box (a rectangle in 2D, whose z size is the thickness).
    Box {
        /// Edge lengths [m].
        size: DVec3,
    },
    /// A circular cylinder.
    Cylinder {
        /// Diameter [m].
        diameter: f64,
        /// Length along the axis [m].
        length: f64,
        /// The cylinder axis.
        axis: Axis,
    },
    /// A disc: a short cylinder (a circle in 2D, whose axis is z).
    Disc {
        /// Diameter [m].
        diameter: f64,
        /// Thickness along the axis [m].
        thickness: f64,
        /// The disc axis.
        axis: Axis,
    },
}

impl Shape {
    /// Outer dimensions along x, y, z [m].
    pub fn extent(&self) -> DVec3 {
        match *self {
            Shape::Box { size } => size,
            Shape::Cylinder {
                diameter,
                length,
                axis,
            }
            | Shape::Disc {
                diameter,
                thickness: length,
                axis,
            } => {
                let mut e = DVec3::splat(diameter);
                e[axis.index()] = length;
                e
            }
        }
    }

    fn round(&self) -> Option<(f64, Axis)> {
        match *self {
            Shape::Box { .. } => None,
            Shape::Cylinder { diameter, axis, .. } | Shape::Disc { diameter, axis, .. } => {
                Some((diameter, axis))
            }
        }
    }
}

/// Everything needed to build a specimen's geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpecimenSpec {
    /// The packing.
    pub lattice: Lattice,
    /// Element size d [m].
    pub element_size: f64,
    /// The shape.
    pub shape: Shape,
    /// Random displacement of the centres, as a fraction of d (0 = regular).
    pub jitter: f64,
    /// Seed of the jitter.
    pub seed: u64,
    /// Axes along which the specimen is periodic.
    pub periodic: [bool; 3],
}

/// Errors in building a specimen.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SpecimenError {
    /// Element size too large for the specimen.
    #[error("element size {d} m is larger than the specimen ({what} = {size} m)")]
    ElementTooLarge {
        /// Element size.
        d: f64,
        /// Which dimension.
        what: &'static str,
        /// Its value.
        size: f64,
    },
    /// A periodic axis with too few lattice periods.
    #[error("the specimen is periodic along {axis:?} but only {cells} lattice period(s) long; at least 2 are needed")]
    PeriodicTooShort {
        /// The axis.
        axis: Axis,
        /// Periods along it.
        cells: i64,
    },
    /// A round shape cannot be periodic across its curved surface.
    #[error("a {shape} cannot be periodic along {axis:?}, which crosses its curved surface")]
    RoundPeriodic {
        /// Shape name.
        shape: &'static str,
        /// The axis.
        axis: Axis,
    },
    /// A 2D shape needs its round axis along z.
    #[error("in 2D a disc's axis must be z")]
    PlaneAxis,
    /// The geometry build failed.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// Nothing left after carving.
    #[error("the shape contains no element centre")]
    Empty,
}

/// A carved specimen: element geometry and bonds, before materials.
#[derive(Clone, Debug)]
pub struct Specimen {
    /// The specification it was built from.
    pub spec: SpecimenSpec,
    /// Element centres [m].
    pub positions: Vec<DVec3>,
    /// Element volumes [m³].
    pub volumes: Vec<f64>,
    /// Bonds: (i, j, image, area, q_ij, q_ji).
    pub bonds: Vec<Bond>,
    /// Size of the periodic cell (the block) [m].
    pub cell: DVec3,
    /// Physical size of the specimen along each axis [m]: the block size,
    /// or the diameter across a round shape.
    pub size: DVec3,
    /// Quality of the consistency condition, measured on the block.
    pub geometry: GeometryReport,
}

/// One bond of a specimen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bond {
    /// First element.
    pub i: u32,
    /// Second element.
    pub j: u32,
    /// Periodic image of j.
    pub image: [i8; 3],
    /// Contact area [m²].
    pub area: f64,
    /// q⁰_ij [m].
    pub q_i: f64,
    /// q⁰_ji [m].
    pub q_j: f64,
    /// Initial centre-to-centre vector [m].
    pub rvec: DVec3,
}

impl Specimen {
    /// Build the specimen.
    pub fn build(spec: &SpecimenSpec) -> Result<Specimen, SpecimenError> {
        let lat = spec.lattice;
        let dim = lat.dimension();
        let d = spec.element_size;
        let extent = spec.shape.extent();
        let names = ["size x", "size y", "size z"];
        for a in 0..dim {
            if extent[a] < d {
                return Err(SpecimenError::ElementTooLarge {
                    d,
                    what: names[a],
                    size: extent[a],
                });
            }
        }
        if let Some((_, axis)) = spec.shape.round() {
            if dim == 2 && axis != Axis::Z {
                return Err(SpecimenError::PlaneAxis);
            }
            for a in 0..3 {
                if a != axis.index() && spec.periodic[a] {
                    let shape = if matches!(spec.shape, Shape::Disc { .. }) {
                        "disc"
                    } else {
                        "cylinder"
                    };
                    return Err(SpecimenError::RoundPeriodic {
                        shape,
                        axis: Axis::from_index(a),
                    });
                }
            }
        }
        let thickness = if dim == 2 { extent.z } else { 0.0 };
        let mut grid = [1i64; 3];
        for (a, g) in grid.iter_mut().enumerate().take(dim) {
            *g = lat.grid_count(a, extent[a], d);
            let cells = *g / lat.period()[a];
            if spec.periodic[a] && cells < 2 {
                return Err(SpecimenError::PeriodicTooShort {
                    axis: Axis::from_index(a),
                    cells,
                });
            }
        }
        let mut block = LatticeBlock::new(lat, d, grid, thickness);
        let geo = build_geometry(&mut block, spec.jitter, spec.seed, thickness)?;
        // Carve.
        let round = spec.shape.round();
        let inside = |x: DVec3, h: &[i64; 3]| -> bool {
            let _ = h;
            match round {
                None => true,
                Some((diameter, axis)) => {
                    let mut r = x;
                    r[axis.index()] = 0.0;
                    if dim == 2 {
                        r.z = 0.0;
                    }
                    r.length() <= 0.5 * diameter * (1.0 + 1e-9)
                }
            }
        };
        let mut map = vec![u32::MAX; block.positions.len()];
        let mut positions = Vec::new();
        let mut volumes = Vec::new();
        for (k, x) in block.positions.iter().enumerate() {
            // Decide by the regular site so that the jitter does not fray the
            // outline.
            let unit = lat.unit(d);
            let h = block.grid_coords[k];
            let site = -0.5 * block.size
                + 0.5 * unit
                + DVec3::new(
                    h[0] as f64 * unit.x,
                    h[1] as f64 * unit.y,
                    h[2] as f64 * unit.z,
                );
            if inside(site, &h) {
                map[k] = positions.len() as u32;
                positions.push(*x);
                volumes.push(geo.volumes[k]);
            }
        }
        if positions.is_empty() {
            return Err(SpecimenError::Empty);
        }
        let mut bonds = Vec::new();
        // Outward normals of the free surfaces an element lies on, from the
        // bonds it lost in the carving: the radial direction of a round
        // shape, the face normal of a non-periodic block face.
        let mut normals: Vec<Vec<DVec3>> = vec![Vec::new(); positions.len()];
        for (k, p) in block.pairs.iter().enumerate() {
            let (mi, mj) = (map[p.i as usize], map[p.j as usize]);
            let cut: Vec<usize> = (0..3)
                .filter(|&a| p.image[a] != 0 && !spec.periodic[a])
                .collect();
            if mi == u32::MAX || mj == u32::MAX || !cut.is_empty() {
                for (m, other, sign) in [(mi, mj, 1.0), (mj, mi, -1.0)] {
                    if m == u32::MAX {
                        continue;
                    }
                    let list = &mut normals[m as usize];
                    if other == u32::MAX {
                        if let Some((_, axis)) = round {
                            let mut r = positions[m as usize];
                            r[axis.index()] = 0.0;
                            r.z *= (dim == 3) as u8 as f64;
                            list.push(r.normalize_or_zero());
                        }
                    }
                    for &a in &cut {
                        let mut v = DVec3::ZERO;
                        v[a] = sign * (p.image[a] as f64).signum();
                        list.push(v);
                    }
                }
                continue;
            }
            let rvec = block.bond_vector(p);
            let r = rvec.length();
            bonds.push(Bond {
                i: mi,
                j: mj,
                image: p.image,
                area: geo.areas[k],
                q_i: 0.5 * r,
                q_j: 0.5 * r,
                rvec,
            });
        }
        if let Some((_, axis)) = round {
            // On the staircase outline of a round shape the radial direction
            // and the direction of the lost bonds, −Σ_j S_ij n_ij, can differ
            // much: take both as free normals where they do (the deficit may
            // lie in their span), so that positive areas can meet the rest.
            let mut closure = vec![DVec3::ZERO; positions.len()];
            for b in &bonds {
                let n = b.rvec.normalize();
                closure[b.i as usize] += b.area * n;
                closure[b.j as usize] -= b.area * n;
            }
            for (k, list) in normals.iter_mut().enumerate() {
                let radial = list.iter().any(|v| v[axis.index()].abs() < 0.5);
                let mut c = -closure[k];
                if dim == 2 {
                    c.z = 0.0;
                }
                if radial && c.length() > 1e-6 * bonds[0].area {
                    list.push(c.normalize());
                }
            }
        }
        let mut geometry = geo.report;
        surface_correction(
            &positions,
            &volumes,
            &mut bonds,
            &normals,
            dim,
            spec.jitter == 0.0,
            &mut geometry,
        )?;
        let mut size = block.size;
        if let Some((diameter, axis)) = round {
            for a in 0..dim {
                if a != axis.index() {
                    size[a] = diameter;
                }
            }
        }
        Ok(Specimen {
            spec: spec.clone(),
            positions,
            volumes,
            bonds,
            cell: block.size,
            size,
            geometry,
        })
    }

    /// Total element volume [m³].
    pub fn volume(&self) -> f64 {
        self.volumes.iter().sum()
    }

    /// Length along `axis` [m].
    pub fn length(&self, axis: Axis) -> f64 {
        self.size[axis.index()]
    }

    /// Cross-section normal to `axis` for nominal stresses [m²]: the element
    /// volume divided by the length, so that a staircase outline is measured
    /// by the material it holds.
    pub fn cross_section(&self, axis: Axis) -> f64 {
        self.volume() / self.length(axis)
    }
}

/// Layers of elements, counted from the surface, whose bonds among
/// themselves may change area in the surface correction.
const SURFACE_BAND: usize = 2;

/// Weight of the least-squares rows that keep the deviatoric fabric of an
/// interior element of a jittered packing, against the rows of the surface
/// deficit (weight 1).
const INTERIOR_WEIGHT: f64 = 3.0;

/// Bonds that the correction would shrink below this factor weigh more in
/// the norm (their change divided by 0.3 each time) and the correction is
/// solved again.
const MIN_FACTOR: f64 = 0.25;

/// `e_a ⊗ e_b` symmetrized and normalized (Frobenius norm 1) for an
/// orthonormal pair.
fn sym_unit(a: DVec3, b: DVec3, same: bool) -> Sym {
    if same {
        Sym::sym_outer(a, a)
    } else {
        Sym::sym_outer(a, b).scale(std::f64::consts::SQRT_2)
    }
}

/// Orthonormal normals (as found, merging near-parallel ones) and the
/// orthonormal complement spanning the free-surface tangents.
fn surface_frame(found: &[DVec3], dim: usize) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut basis: Vec<DVec3> = Vec::new();
    let add = |v: DVec3, basis: &mut Vec<DVec3>, tol: f64| {
        let mut w = v;
        for b in basis.iter() {
            w -= w.dot(*b) * *b;
        }
        if w.length() > tol && basis.len() < dim {
            basis.push(w.normalize());
            true
        } else {
            false
        }
    };
    for &v in found {
        add(v, &mut basis, 0.3);
    }
    let k = basis.len();
    for e in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().take(dim) {
        add(e, &mut basis, 0.3);
    }
    let t = basis.split_off(k);
    (basis, t)
}

/// The surface correction of a carved specimen (see docs/model.md, "Free
/// surfaces"): the areas of bonds near free surfaces change by the
/// least-norm relative amounts that
///
/// * keep every element's closure along every direction it had it — all of
///   them inside, the tangents of its free surfaces on a surface (hard);
/// * keep the fabric Σ q S n⊗n of every interior element — all of it with
///   `exact` (hard), else its trace (the element volume) hard and its
///   deviator in least squares;
/// * make the fabric deficit M = Ω I − F of a surface element lie in the
///   span of its free normals: the components t⊗t and n⊗t (t a surface
///   tangent, n a free normal) of Ω I − F vanish in least squares.
///
/// With `exact` (regular lattices) only the bonds between two surface
/// elements may change, which keeps the interior exact by construction;
/// where that cannot be met with areas above [`MIN_FACTOR`] (or at all),
/// and on jittered packings, the bonds among the elements within
/// [`SURFACE_BAND`] layers of the surface may change. Element volumes do
/// not change. The residuals go into `report`.
fn surface_correction(
    positions: &[DVec3],
    volumes: &[f64],
    bonds: &mut [Bond],
    normals: &[Vec<DVec3>],
    dim: usize,
    exact: bool,
    report: &mut GeometryReport,
) -> Result<(), GeometryError> {
    let n = positions.len();
    let on_surface: Vec<bool> = normals.iter().map(|f| !f.is_empty()).collect();
    let (start, inc) = crate::geometry::incidence(n, bonds.len(), |k| (bonds[k].i, bonds[k].j));
    // The other end of an incidence.
    let other = |c: u32| {
        let b = &bonds[(c >> 1) as usize];
        if c & 1 == 0 {
            b.j
        } else {
            b.i
        }
    };
    // Distance in bonds from the surface, up to the band.
    let mut depth = vec![usize::MAX; n];
    let mut front: Vec<usize> = (0..n).filter(|&i| on_surface[i]).collect();
    for &i in &front {
        depth[i] = 0;
    }
    let band_depth = if exact { 1 } else { SURFACE_BAND };
    for level in 1..band_depth {
        let mut next = Vec::new();
        for &i in &front {
            for &c in &inc[start[i] as usize..start[i + 1] as usize] {
                let j = other(c);
                if depth[j as usize] == usize::MAX {
                    depth[j as usize] = level;
                    next.push(j as usize);
                }
            }
        }
        front = next;
    }
    drop((start, inc, front));
    let band = |i: u32| depth[i as usize] < band_depth;
    // The problem holds only what the correction can touch: the pairs of
    // the band's elements and both their ends (the "members"); every
    // other element keeps its areas, and rows without an active pair take
    // no part in the projection.
    let sub: Vec<usize> = (0..bonds.len())
        .filter(|&k| band(bonds[k].i) || band(bonds[k].j))
        .collect();
    let mut local = vec![u32::MAX; n];
    for &k in &sub {
        local[bonds[k].i as usize] = 0;
        local[bonds[k].j as usize] = 0;
    }
    let members: Vec<usize> = (0..n).filter(|&i| local[i] == 0).collect();
    for (m, &i) in members.iter().enumerate() {
        local[i] = m as u32;
    }
    let w_int = INTERIOR_WEIGHT;
    let ends: Vec<(usize, usize)> = sub
        .iter()
        .map(|&k| {
            (
                local[bonds[k].i as usize] as usize,
                local[bonds[k].j as usize] as usize,
            )
        })
        .collect();
    let bnormals: Vec<DVec3> = sub.iter().map(|&k| bonds[k].rvec.normalize()).collect();
    let areas: Vec<f64> = sub.iter().map(|&k| bonds[k].area).collect();
    let q: Vec<(f64, f64)> = sub.iter().map(|&k| (bonds[k].q_i, bonds[k].q_j)).collect();
    let active: Vec<bool> = sub
        .iter()
        .map(|&k| band(bonds[k].i) && band(bonds[k].j))
        .collect();
    let mut weight: Vec<f64> = active.iter().map(|&a| a as u8 as f64).collect();
    let in_band: Vec<bool> = members.iter().map(|&i| band(i as u32)).collect();
    let m_surface: Vec<bool> = members.iter().map(|&i| on_surface[i]).collect();
    let m_positions: Vec<DVec3> = members.iter().map(|&i| positions[i]).collect();
    let m_volumes: Vec<f64> = members.iter().map(|&i| volumes[i]).collect();
    // The closure of the elements outside the band does not change.
    let outside_closure = closure_max_outside(bonds, n, &depth, band_depth, dim);
    let axes = [DVec3::X, DVec3::Y, DVec3::Z];
    let rows: Vec<ElementRows> = members
        .iter()
        .map(|&i| {
            let mut er = ElementRows::default();
            if on_surface[i] {
                let (nrm, tan) = surface_frame(&normals[i], dim);
                er.closure = tan.clone();
                for (a, &ta) in tan.iter().enumerate() {
                    for &tb in &tan[a..] {
                        er.soft.push(sym_unit(ta, tb, ta == tb));
                    }
                    for &nc in &nrm {
                        er.soft.push(sym_unit(nc, ta, false));
                    }
                }
                let mut iso = Sym::ZERO;
                for e in axes.iter().take(dim) {
                    iso = iso.add(&Sym::sym_outer(*e, *e).scale(volumes[i]));
                }
                er.fabric_target = Some(iso);
                er.closure_target = Some(DVec3::ZERO);
            } else {
                er.closure = axes[..dim].to_vec();
                let mut full = Vec::new();
                for a in 0..dim {
                    for b in a..dim {
                        full.push(sym_unit(axes[a], axes[b], a == b));
                    }
                }
                if exact {
                    er.hard = full;
                } else {
                    // Trace, then the deviator in an orthonormal basis.
                    let mut iso = Sym::ZERO;
                    for e in axes.iter().take(dim) {
                        iso = iso.add(&Sym::sym_outer(*e, *e));
                    }
                    er.hard.push(iso.scale(1.0 / (dim as f64).sqrt()));
                    let d01 = Sym::sym_outer(axes[0], axes[0])
                        .add(&Sym::sym_outer(axes[1], axes[1]).scale(-1.0))
                        .scale(std::f64::consts::FRAC_1_SQRT_2);
                    er.soft.push(d01.scale(w_int));
                    if dim == 3 {
                        let d2 = Sym::sym_outer(axes[0], axes[0])
                            .add(&Sym::sym_outer(axes[1], axes[1]))
                            .add(&Sym::sym_outer(axes[2], axes[2]).scale(-2.0))
                            .scale(1.0 / 6f64.sqrt());
                        er.soft.push(d2.scale(w_int));
                    }
                    for a in 0..dim {
                        for b in a + 1..dim {
                            er.soft.push(sym_unit(axes[a], axes[b], false).scale(w_int));
                        }
                    }
                }
                er.fabric_target = None;
            }
            er
        })
        .collect();
    let before = surface_residuals(
        &rows, &ends, &bnormals, &areas, &areas, &q, &m_volumes, &m_surface, &in_band,
    );
    let mut sol;
    let mut rounds = 0;
    loop {
        let pairs = ProjectionPairs {
            ends: &ends,
            normals: &bnormals,
            areas: &areas,
            q: &q,
            weight: &weight,
        };
        sol = match area_projection(&rows, &m_positions, &m_volumes, &pairs, dim) {
            Ok(s) => s,
            // A regular interior held exactly can leave the hard rows
            // inconsistent (a staircase outline); hold only its volumes
            // then, as on a jittered packing.
            Err(GeometryError::NoConvergence { .. }) if exact => {
                return surface_correction(positions, volumes, bonds, normals, dim, false, report);
            }
            Err(e) => return Err(e),
        };
        rounds += 1;
        let mut again = false;
        for (w, x) in weight.iter_mut().zip(&sol.x) {
            if *w > 0.0 && 1.0 + x < MIN_FACTOR {
                *w *= 0.3;
                again = true;
            }
        }
        if !again || rounds == 4 {
            break;
        }
    }
    if exact && sol.x.iter().any(|x| 1.0 + x < MIN_FACTOR) {
        // Only the bonds among surface elements are free on a regular
        // lattice held exactly; where that needs too much, free the next
        // layer as on a jittered packing.
        return surface_correction(positions, volumes, bonds, normals, dim, false, report);
    }
    let new: Vec<f64> = areas
        .iter()
        .zip(&sol.x)
        .map(|(s, x)| s * (1.0 + x))
        .collect();
    let after = surface_residuals(
        &rows, &ends, &bnormals, &new, &areas, &q, &m_volumes, &m_surface, &in_band,
    );
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (l, &k) in sub.iter().enumerate() {
        if active[l] {
            lo = lo.min(1.0 + sol.x[l]);
            hi = hi.max(1.0 + sol.x[l]);
        }
        bonds[k].area = new[l];
    }
    if lo < 0.05 {
        return Err(GeometryError::SurfaceArea { factor: lo });
    }
    report.surface = SurfaceReport {
        elements: on_surface.iter().filter(|&&s| s).count(),
        closure_max: after.closure_max.max(outside_closure),
        fabric_rms_before: before.fabric_rms,
        fabric_rms: after.fabric_rms,
        fabric_max: after.fabric_max,
        interior_change_max: after.interior_max,
        hard_residual: sol.hard_residual,
        area_factor_range: if lo <= hi { [lo, hi] } else { [1.0, 1.0] },
        iterations: sol.iterations,
        passes: sol.passes,
        exact_interior: exact,
    };
    Ok(())
}

/// The largest closure |C_i| / Σ S of the elements outside the band of a
/// surface correction (which it does not change): interior elements, whose
/// closure is held along every axis.
fn closure_max_outside(
    bonds: &[Bond],
    n: usize,
    depth: &[usize],
    band_depth: usize,
    dim: usize,
) -> f64 {
    let mut c = vec![DVec3::ZERO; n];
    let mut ssum = vec![0.0; n];
    for b in bonds {
        let (i, j) = (b.i as usize, b.j as usize);
        let (nk, s) = (b.rvec.normalize(), b.area);
        c[i] += s * nk;
        c[j] -= s * nk;
        ssum[i] += s;
        ssum[j] += s;
    }
    let axes = [DVec3::X, DVec3::Y, DVec3::Z];
    (0..n)
        .filter(|&i| depth[i] >= band_depth && ssum[i] > 0.0)
        .map(|i| {
            let cl: f64 = axes[..dim]
                .iter()
                .map(|t| t.dot(c[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            cl / ssum[i]
        })
        .fold(0.0, f64::max)
}

struct Residuals {
    closure_max: f64,
    fabric_rms: f64,
    fabric_max: f64,
    interior_max: f64,
}

/// The residuals of the rows of a surface correction at the given areas:
/// closure along the kept directions over Σ S (of the elements `counted`,
/// whose pairs are all there), the norm of the soft fabric rows of surface
/// elements over Ω (rms and max), and the largest change of an interior
/// element's fabric over Ω, against the carved areas `reference`.
#[allow(clippy::too_many_arguments)]
fn surface_residuals(
    rows: &[ElementRows],
    ends: &[(usize, usize)],
    normals: &[DVec3],
    areas: &[f64],
    reference: &[f64],
    q: &[(f64, f64)],
    volumes: &[f64],
    on_surface: &[bool],
    counted: &[bool],
) -> Residuals {
    let n = rows.len();
    let mut c = vec![DVec3::ZERO; n];
    let mut ssum = vec![0.0; n];
    let mut f = vec![Sym::ZERO; n];
    let mut df = vec![Sym::ZERO; n];
    for (k, &(i, j)) in ends.iter().enumerate() {
        let (nk, s) = (normals[k], areas[k]);
        c[i] += s * nk;
        c[j] -= s * nk;
        ssum[i] += s;
        ssum[j] += s;
        let o = Sym::sym_outer(nk, nk);
        f[i] = f[i].add(&o.scale(s * q[k].0));
        f[j] = f[j].add(&o.scale(s * q[k].1));
        let ds = s - reference[k];
        df[i] = df[i].add(&o.scale(ds * q[k].0));
        df[j] = df[j].add(&o.scale(ds * q[k].1));
    }
    let mut out = Residuals {
        closure_max: 0.0,
        fabric_rms: 0.0,
        fabric_max: 0.0,
        interior_max: 0.0,
    };
    let mut count = 0usize;
    for i in 0..n {
        let er = &rows[i];
        let cl: f64 = er
            .closure
            .iter()
            .map(|t| t.dot(c[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if counted[i] && ssum[i] > 0.0 {
            out.closure_max = out.closure_max.max(cl / ssum[i]);
        }
        if on_surface[i] {
            let target = er.fabric_target.unwrap_or(f[i]);
            let d = target.add(&f[i].scale(-1.0));
            let m: f64 = er
                .soft
                .iter()
                .map(|g| sym_ddot(g, &d).powi(2))
                .sum::<f64>()
                .sqrt()
                / volumes[i];
            out.fabric_rms += m * m;
            out.fabric_max = out.fabric_max.max(m);
            count += 1;
        } else {
            out.interior_max = out
                .interior_max
                .max(sym_ddot(&df[i], &df[i]).sqrt() / volumes[i]);
        }
    }
    out.fabric_rms = (out.fabric_rms / count.max(1) as f64).sqrt();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(shape: Shape) -> SpecimenSpec {
        SpecimenSpec {
            lattice: Lattice::Fcc,
            element_size: 1e-3,
            shape,
            jitter: 0.0,
            seed: 1,
            periodic: [false; 3],
        }
    }

    #[test]
    fn cylinder_volume_is_close_to_the_nominal_one() {
        let s = Specimen::build(&spec(Shape::Cylinder {
            diameter: 20e-3,
            length: 20e-3,
            axis: Axis::Z,
        }))
        .unwrap();
        let nominal = std::f64::consts::PI * 1e-4 * s.length(Axis::Z);
        assert!(
            (s.volume() / nominal - 1.0).abs() < 0.03,
            "{}",
            s.volume() / nominal
        );
    }

    #[test]
    fn element_larger_than_specimen_is_refused() {
        let e = Specimen::build(&spec(Shape::Box {
            size: DVec3::new(0.5e-3, 5e-3, 5e-3),
        }))
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "element size 0.001 m is larger than the specimen (size x = 0.0005 m)"
        );
    }

    #[test]
    fn free_box_has_no_periodic_bonds_and_periodic_one_has_all() {
        let mut sp = spec(Shape::Box {
            size: DVec3::splat(4e-3),
        });
        let free = Specimen::build(&sp).unwrap();
        assert!(free.bonds.iter().all(|b| b.image == [0, 0, 0]));
        sp.periodic = [true; 3];
        let per = Specimen::build(&sp).unwrap();
        assert_eq!(per.bonds.len(), 6 * per.positions.len());
    }
}
