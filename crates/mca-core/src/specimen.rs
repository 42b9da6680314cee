//! Specimens carved from a packing: box, cylinder, disc.
//!
//! A specimen is cut from a periodic lattice block (jittered and closed first,
//! see [`crate::geometry::closure`]) by keeping the elements whose centres lie
//! inside the shape. Bonds across a periodic face are kept only along the
//! axes the specimen is periodic in; the element volumes and contact areas
//! are those of the block, so an element on a free surface simply lacks its
//! outer neighbours.

use crate::geometry::{build_geometry, GeometryError, GeometryReport, Lattice, LatticeBlock};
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
        for (k, p) in block.pairs.iter().enumerate() {
            let (mi, mj) = (map[p.i as usize], map[p.j as usize]);
            if mi == u32::MAX || mj == u32::MAX {
                continue;
            }
            if (0..3).any(|a| p.image[a] != 0 && !spec.periodic[a]) {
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
            geometry: geo.report,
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
