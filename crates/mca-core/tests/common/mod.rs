//! Builders shared by the physics tests.
#![allow(dead_code)]

use glam::{DMat3, DVec3};
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};

pub const D: f64 = 1e-3;

pub fn material(nu: f64) -> Material {
    Material {
        name: "test".into(),
        density: 2500.0,
        youngs_modulus: 30e9,
        poisson_ratio: nu,
        plasticity: None,
        fracture: None,
        friction: 0.0,
        kinetics: None,
    }
}

/// (lattice, jitter) of the three 3D packings the patch tests run on.
pub const PACKINGS: [(Lattice, f64); 3] = [
    (Lattice::Fcc, 0.0),
    (Lattice::SimpleCubic, 0.0),
    (Lattice::Fcc, 0.05),
];

pub fn specimen(lattice: Lattice, jitter: f64, size: DVec3, periodic: [bool; 3]) -> Specimen {
    Specimen::build(&SpecimenSpec {
        lattice,
        element_size: D,
        shape: Shape::Box { size },
        jitter,
        seed: 42,
        periodic,
    })
    .unwrap()
}

pub fn sim(spec: &Specimen, nu: f64, kappa: f64) -> Simulation {
    let n = spec.positions.len();
    Simulation::new(spec, vec![material(nu)], vec![0; n], kappa).unwrap()
}

/// Velocities drawn uniformly from ±`amplitude` in each component, element
/// after element, from the seeded `seed`.
pub fn random_velocities(sim: &mut Simulation, seed: u64, amplitude: f64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for v in sim.elements.vel.iter_mut() {
        *v = DVec3::new(
            rng.gen_range(-amplitude..amplitude),
            rng.gen_range(-amplitude..amplitude),
            rng.gen_range(-amplitude..amplitude),
        );
    }
}

/// A pool of `threads` threads.
pub fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

/// A pressure `p` on every exposed face of `sim`, ramped over `ramp`.
pub fn press_surface(sim: &mut Simulation, p: f64, ramp: f64) {
    let a = sim.surface_area_vectors();
    let members: Vec<u32> = (0..a.len() as u32)
        .filter(|&k| a[k as usize].length() > 0.0)
        .collect();
    let area = members.iter().map(|&k| a[k as usize]).collect();
    sim.loads.push(mca_core::loading::SurfaceLoad {
        members,
        area,
        pressure: p,
        ramp,
    });
}

/// A fully periodic cell of about `cells` element sizes across.
pub fn periodic_cell(lattice: Lattice, jitter: f64, across: f64, nu: f64) -> Simulation {
    let s = specimen(lattice, jitter, DVec3::splat(across * D), [true; 3]);
    sim(&s, nu, 0.15)
}

/// Strain a periodic cell homogeneously: the velocity gradient `l` ramps in
/// over `ramp_steps` and acts until the strain reaches about `strain` in the
/// largest component; then, if `relax_steps > 0`, the flow stops and the cell
/// relaxes with damping. Returns the steps run under flow.
pub fn strain_cell(sim: &mut Simulation, dir: DMat3, strain: f64, relax_steps: usize) {
    let ramp_steps = 400.0;
    let ramp = ramp_steps * sim.dt;
    let hold = 200.0 * sim.dt;
    // ∫ ramp: the sine ramp contributes 2 t_r / π of a full-rate interval.
    let t_eff = 2.0 * ramp / std::f64::consts::PI + hold;
    let rate = strain / t_eff;
    sim.cell.velocity_gradient = dir * rate;
    sim.cell.ramp = ramp;
    let steps = ((ramp + hold) / sim.dt).round() as usize;
    for _ in 0..steps {
        sim.step();
    }
    if relax_steps > 0 {
        sim.cell.velocity_gradient = DMat3::ZERO;
        sim.cell.stress_control = [None; 3];
        relax(sim, relax_steps);
    }
}

/// Damped relaxation near critical damping of the lowest cell modes.
pub fn relax(sim: &mut Simulation, steps: usize) {
    let old = sim.damping;
    sim.damping = 0.05 / sim.dt;
    for _ in 0..steps {
        sim.step();
    }
    sim.damping = old;
    // Settle the last damping transient out of the velocities.
    for v in sim.elements.vel.iter_mut() {
        *v = DVec3::ZERO;
    }
}

/// Time at which `series` first crosses `level`, interpolated within a step.
pub fn crossing(times: &[f64], series: &[f64], level: f64) -> f64 {
    for k in 1..series.len() {
        if series[k - 1] < level && series[k] >= level {
            let f = (level - series[k - 1]) / (series[k] - series[k - 1]);
            return times[k - 1] + f * (times[k] - times[k - 1]);
        }
    }
    panic!("level {level} never reached");
}

/// Speed of a ramped velocity front along x in a bar of length `len`
/// centred on the origin (3D or 2D): the left end is driven at 0.1 m/s,
/// ramped over 20 d / c_p, and the half-amplitude point of the slab-average
/// velocity is timed at x = ∓len/4.
pub fn pulse_speed(s: &mut Simulation, len: f64, c_p: f64) -> f64 {
    use mca_core::loading::{Driver, Group, Selection};
    let v0 = 0.1;
    let left = Selection::Layer {
        axis: mca_core::Axis::X,
        max: false,
        depth: 0.2 * D,
    }
    .select(&s.elements.pos);
    let g = s.add_group(Group {
        name: "left".into(),
        members: left,
    });
    s.drivers.push(Driver {
        group: g,
        velocity: [Some(v0), None, None],
        ramp: 20.0 * D / c_p,
        release: None,
        fix_rotation: false,
    });
    let stations = [-0.25 * len, 0.25 * len];
    let slabs: Vec<Vec<usize>> = stations
        .iter()
        .map(|x0| {
            (0..s.elements.len())
                .filter(|&k| (s.elements.pos0[k].x - x0).abs() < 1.5 * D)
                .collect()
        })
        .collect();
    let mut times = Vec::new();
    let mut v = [Vec::new(), Vec::new()];
    while s.time < 0.8 * len / c_p + 20.0 * D / c_p {
        s.step();
        times.push(s.time);
        for (a, slab) in slabs.iter().enumerate() {
            v[a].push(slab.iter().map(|&k| s.elements.vel[k].x).sum::<f64>() / slab.len() as f64);
        }
    }
    let t0 = crossing(&times, &v[0], 0.5 * v0);
    let t1 = crossing(&times, &v[1], 0.5 * v0);
    (stations[1] - stations[0]) / (t1 - t0)
}

/// Energy drift over a run: the slope of a least-squares line of `e`
/// against `t`, times the run's length, over the initial energy `e0`.
pub fn energy_drift(t: &[f64], e: &[f64], e0: f64) -> f64 {
    let n = t.len() as f64;
    let (mt, me) = (t.iter().sum::<f64>() / n, e.iter().sum::<f64>() / n);
    let slope = t
        .iter()
        .zip(e)
        .map(|(a, b)| (a - mt) * (b - me))
        .sum::<f64>()
        / t.iter().map(|a| (a - mt).powi(2)).sum::<f64>();
    slope * (t[t.len() - 1] - t[0]) / e0
}

pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
