//! Run outputs in a directory: `history.csv`, `frames.pvd` + `pairs.pvd`
//! with `frames/*.vtu`, `summary.json` and the resolved scenario.

use crate::atomic::write_atomic;
use crate::vtu::{write_pvd, write_vtu, ArrayData, Cells, DataArray, Piece, PvdEntry};
use mca_core::Simulation;
use mca_lab::{Observer, Row};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Files a run writes, so that `--force` removes only these.
pub const OUTPUT_NAMES: [&str; 13] = [
    "history.csv",
    "cracks.csv",
    "fragments.csv",
    "frames.pvd",
    "pairs.pvd",
    "frames",
    "summary.json",
    "scenario.resolved.toml",
    "checkpoint.mca",
    "bars.csv",
    "bars.png",
    "shpb.csv",
    "shpb.png",
];

/// Writes a run's outputs into a directory.
pub struct RunWriter {
    dir: PathBuf,
    history: BufWriter<File>,
    pvd: Vec<PvdEntry>,
    pairs_pvd: Vec<PvdEntry>,
    pair_frames: bool,
    header_written: bool,
    cell: bool,
    cracks: Option<BufWriter<File>>,
    /// Callback for progress: (step, n_steps).
    pub on_progress: Option<Box<dyn FnMut(u64, u64) + Send>>,
    /// The scenario's name, kept in checkpoints.
    pub scenario: String,
}

impl RunWriter {
    /// Open the outputs in `dir` (which must exist).
    pub fn new(dir: &Path, pair_frames: bool, cell: bool) -> std::io::Result<RunWriter> {
        std::fs::create_dir_all(dir.join("frames"))?;
        let history = BufWriter::with_capacity(1 << 16, File::create(dir.join("history.csv"))?);
        Ok(RunWriter {
            dir: dir.to_path_buf(),
            history,
            pvd: Vec::new(),
            pairs_pvd: Vec::new(),
            pair_frames,
            header_written: false,
            cell,
            cracks: None,
            on_progress: None,
            scenario: String::new(),
        })
    }

    /// Reopen the outputs of a checkpointed run in `dir`: history.csv and
    /// cracks.csv are cut back to where the checkpoint left them (anything
    /// written after it is written again), the frame lists restored.
    pub fn resume(
        dir: &Path,
        pair_frames: bool,
        cell: bool,
        state: &crate::checkpoint::WriterState,
    ) -> std::io::Result<RunWriter> {
        let reopen = |name: &str, len: u64| -> std::io::Result<BufWriter<File>> {
            let f = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(dir.join(name))?;
            if f.metadata()?.len() < len {
                return Err(std::io::Error::other(format!(
                    "{name} is shorter than the checkpoint says ({len} bytes)"
                )));
            }
            f.set_len(len)?;
            let mut f = f;
            use std::io::Seek;
            f.seek(std::io::SeekFrom::End(0))?;
            Ok(BufWriter::with_capacity(1 << 16, f))
        };
        let history = reopen("history.csv", state.history_len)?;
        let cracks = match state.cracks_len {
            Some(len) => {
                let f = reopen("cracks.csv", len)?;
                Some(BufWriter::with_capacity(
                    1 << 20,
                    f.into_inner().map_err(|e| e.into_error())?,
                ))
            }
            None => {
                let p = dir.join("cracks.csv");
                if p.exists() {
                    std::fs::remove_file(p)?;
                }
                None
            }
        };
        Ok(RunWriter {
            dir: dir.to_path_buf(),
            history,
            pvd: state.pvd.clone(),
            pairs_pvd: state.pairs_pvd.clone(),
            pair_frames,
            header_written: state.header_written,
            cell,
            cracks,
            on_progress: None,
            scenario: String::new(),
        })
    }

    /// Flush the files and say where they stand.
    pub fn cursors(&mut self) -> std::io::Result<crate::checkpoint::WriterState> {
        self.history.flush()?;
        let history_len = self.history.get_ref().metadata()?.len();
        let cracks_len = match self.cracks.as_mut() {
            Some(c) => {
                c.flush()?;
                Some(c.get_ref().metadata()?.len())
            }
            None => None,
        };
        Ok(crate::checkpoint::WriterState {
            header_written: self.header_written,
            history_len,
            cracks_len,
            pvd: self.pvd.clone(),
            pairs_pvd: self.pairs_pvd.clone(),
        })
    }

    /// Flush the history and the crack log (written, with its header,
    /// even when no bond broke, if `fracture` is set).
    pub fn finish(&mut self, fracture: bool) -> std::io::Result<()> {
        if fracture && self.cracks.is_none() {
            self.cracks(&[])?;
        }
        if let Some(c) = self.cracks.as_mut() {
            c.flush()?;
        }
        self.history.flush()
    }

    fn header(&mut self, sim: &Simulation) -> std::io::Result<()> {
        let mut cols: Vec<String> = [
            "time_s",
            "step",
            "axial_strain",
            "lateral_strain",
            "nominal_stress_pa",
            "mean_stress_pa",
            "stress_xx_pa",
            "stress_yy_pa",
            "stress_zz_pa",
            "stress_yz_pa",
            "stress_xz_pa",
            "stress_xy_pa",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if self.cell {
            for c in ["xx", "yy", "zz", "yz", "xz", "xy"] {
                cols.push(format!("cell_strain_{c}"));
            }
        }
        for g in &sim.groups {
            for a in ["x", "y", "z"] {
                cols.push(format!("reaction_{}_{a}_n", g.name));
            }
        }
        cols.extend(
            [
                "kinetic_energy_j",
                "elastic_energy_j",
                "plastic_work_j",
                "fracture_energy_j",
                "friction_energy_j",
                "external_work_j",
                "energy_balance_j",
            ]
            .map(String::from),
        );
        writeln!(self.history, "{}", cols.join(","))
    }
}

impl Observer for RunWriter {
    fn history(&mut self, sim: &Simulation, row: &Row) -> std::io::Result<()> {
        if !self.header_written {
            self.header(sim)?;
            self.header_written = true;
        }
        let h = &mut self.history;
        write!(
            h,
            "{:e},{},{:e},{:e},{:e},{:e}",
            row.time,
            row.step,
            row.axial_strain,
            row.lateral_strain,
            row.nominal_stress,
            row.stress.mean()
        )?;
        for v in row.stress.0 {
            write!(h, ",{v:e}")?;
        }
        if self.cell {
            for v in row.cell_strain {
                write!(h, ",{v:e}")?;
            }
        }
        for r in &row.reactions {
            write!(h, ",{:e},{:e},{:e}", r.x, r.y, r.z)?;
        }
        let b = &row.energy;
        let balance =
            b.external - (row.kinetic + row.elastic + b.plastic + b.fracture + b.friction);
        writeln!(
            h,
            ",{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
            row.kinetic, row.elastic, b.plastic, b.fracture, b.friction, b.external, balance
        )?;
        // One write per row: a killed run leaves whole lines only.
        self.history.flush()
    }

    fn frame(&mut self, sim: &Simulation, index: u64) -> std::io::Result<()> {
        let name = format!("frames/elements_{index:06}.vtu");
        write_elements(&self.dir.join(&name), sim)?;
        self.pvd.push(PvdEntry {
            time: sim.time,
            file: name,
            part: 0,
        });
        write_pvd(&self.dir.join("frames.pvd"), &self.pvd)?;
        if self.pair_frames {
            let name = format!("frames/pairs_{index:06}.vtu");
            write_pairs(&self.dir.join(&name), sim)?;
            self.pairs_pvd.push(PvdEntry {
                time: sim.time,
                file: name,
                part: 0,
            });
            write_pvd(&self.dir.join("pairs.pvd"), &self.pairs_pvd)?;
        }
        Ok(())
    }

    fn cracks(&mut self, events: &[mca_core::state::BreakEvent]) -> std::io::Result<()> {
        if self.cracks.is_none() {
            let mut f =
                BufWriter::with_capacity(1 << 20, File::create(self.dir.join("cracks.csv"))?);
            writeln!(
                f,
                "time_s,step,pair,i,j,x_m,y_m,z_m,mode,sigma_eq_pa,mean_stress_pa"
            )?;
            self.cracks = Some(f);
        }
        let f = self.cracks.as_mut().unwrap();
        for e in events {
            let mode = match e.mode {
                mca_core::state::BreakMode::Tensile => "tensile",
                mca_core::state::BreakMode::Shear => "shear",
            };
            writeln!(
                f,
                "{:e},{},{},{},{},{:e},{:e},{:e},{mode},{:e},{:e}",
                e.time,
                e.step,
                e.pair,
                e.i,
                e.j,
                e.position.x,
                e.position.y,
                e.position.z,
                e.sigma_eq,
                e.mean_stress
            )?;
        }
        // Whole lines on disk after every step that broke bonds.
        f.flush()
    }

    fn progress(&mut self, step: u64, n_steps: u64) {
        if let Some(f) = self.on_progress.as_mut() {
            f(step, n_steps);
        }
    }

    fn checkpoint(
        &mut self,
        sim: &Simulation,
        progress: &mca_lab::Progress,
    ) -> std::io::Result<()> {
        let state = self.cursors()?;
        crate::checkpoint::write(&self.dir, &self.scenario, sim, progress, &state)
    }
}

/// Elements as points: size, velocity, rotation, spin, displacement, the full
/// stress tensor, mean and von Mises stress, material.
pub fn write_elements(path: &Path, sim: &Simulation) -> std::io::Result<()> {
    sim.assert_stress_current();
    let e = &sim.elements;
    let n = e.len();
    let points: Vec<[f64; 3]> = e.pos.iter().map(|p| p.to_array()).collect();
    // The fields worked out as they are written, value by value (value c
    // of a 3-vector field is component c % 3 of element c / 3).
    let vel = |c: usize| sim.velocity(c / 3)[c % 3];
    let rot = |c: usize| e.rot[c / 3][c % 3];
    let omega = |c: usize| e.omega[c / 3][c % 3];
    let disp = |c: usize| (e.pos[c / 3] - e.pos0[c / 3])[c % 3];
    let stress = |c: usize| e.stress[c / 9].to_row_major()[c % 9];
    let mean = |k: usize| e.stress[k].mean();
    let vm = |k: usize| e.stress[k].von_mises();
    let mat: Vec<i32> = e.material.iter().map(|m| *m as i32).collect();
    let damage = |k: usize| e.damage(k);
    let fragment: Vec<i32> = mca_core::fragments::label(sim)
        .0
        .iter()
        .map(|f| *f as i32)
        .collect();
    let piece = Piece {
        points: &points,
        cells: Cells::Vertices,
        point_data: vec![
            DataArray {
                name: "diameter_m",
                components: 1,
                data: ArrayData::F64(&e.size),
            },
            DataArray {
                name: "velocity_m_per_s",
                components: 3,
                data: ArrayData::F64With(3 * n, &vel),
            },
            DataArray {
                name: "displacement_m",
                components: 3,
                data: ArrayData::F64With(3 * n, &disp),
            },
            DataArray {
                name: "rotation_rad",
                components: 3,
                data: ArrayData::F64With(3 * n, &rot),
            },
            DataArray {
                name: "angular_velocity_rad_per_s",
                components: 3,
                data: ArrayData::F64With(3 * n, &omega),
            },
            DataArray {
                name: "stress_pa",
                components: 9,
                data: ArrayData::F64With(9 * n, &stress),
            },
            DataArray {
                name: "mean_stress_pa",
                components: 1,
                data: ArrayData::F64With(n, &mean),
            },
            DataArray {
                name: "von_mises_stress_pa",
                components: 1,
                data: ArrayData::F64With(n, &vm),
            },
            DataArray {
                name: "material",
                components: 1,
                data: ArrayData::I32(&mat),
            },
            DataArray {
                name: "damage",
                components: 1,
                data: ArrayData::F64With(n, &damage),
            },
            DataArray {
                name: "plastic_strain",
                components: 1,
                data: ArrayData::F64(&e.plastic_strain),
            },
            DataArray {
                name: "fragment",
                components: 1,
                data: ArrayData::I32(&fragment),
            },
        ],
        cell_data: vec![],
    };
    write_vtu(path, &piece)
}

/// Pairs as lines between element centres (pairs across a periodic face
/// are drawn to the element itself, not its image): normal and shear stress
/// and the pair state.
pub fn write_pairs(path: &Path, sim: &Simulation) -> std::io::Result<()> {
    let e = &sim.elements;
    let p = &sim.pairs;
    let points: Vec<[f64; 3]> = e.pos.iter().map(|x| x.to_array()).collect();
    // The fields worked out as they are written.
    let normal = |k: usize| p.mean_sides(k).0;
    let shear = |k: usize| p.mean_sides(k).1.length();
    let state = |k: usize| p.state[k] as u8;
    let periodic = |k: usize| (p.image_of(k) != [0, 0, 0]) as u8;
    let np = p.len();
    let piece = Piece {
        points: &points,
        cells: Cells::LinesBetween(&p.i, &p.j),
        point_data: vec![],
        cell_data: vec![
            DataArray {
                name: "normal_stress_pa",
                components: 1,
                data: ArrayData::F64With(np, &normal),
            },
            DataArray {
                name: "shear_stress_pa",
                components: 1,
                data: ArrayData::F64With(np, &shear),
            },
            DataArray {
                name: "state",
                components: 1,
                data: ArrayData::U8With(np, &state),
            },
            DataArray {
                name: "periodic",
                components: 1,
                data: ArrayData::U8With(np, &periodic),
            },
        ],
    };
    write_vtu(path, &piece)
}

/// Write `fragments.csv` atomically: one row per fragment, largest first
/// (fragment 0 is the largest; the frames' "fragment" field uses the same
/// numbers).
pub fn write_fragments(
    dir: &Path,
    fragments: &[mca_core::fragments::Fragment],
) -> std::io::Result<()> {
    let mut text = String::from("fragment,elements,mass_kg,volume_m3,equivalent_diameter_m\n");
    for (k, f) in fragments.iter().enumerate() {
        text.push_str(&format!(
            "{k},{},{:e},{:e},{:e}\n",
            f.elements, f.mass, f.volume, f.equivalent_diameter
        ));
    }
    write_atomic(&dir.join("fragments.csv"), text.as_bytes())
}

/// Write `summary.json` atomically.
pub fn write_summary(dir: &Path, summary: &serde_json::Value) -> std::io::Result<()> {
    let mut text = serde_json::to_string_pretty(summary)?;
    text.push('\n');
    write_atomic(&dir.join("summary.json"), text.as_bytes())
}
