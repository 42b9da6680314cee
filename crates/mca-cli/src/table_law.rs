//! `mca calibrate --time-law table` and `mca compare`.

use crate::{bad_input, dif_points, failed, log_rates, mode_name, rate_span, Fail};
use mca_io::units::{format_quantity, Dim};
use std::path::Path;

/// A law as the TOML of a `[material.kinetics.*_law]` table, or a constant
/// time as `name_time = ...`.
fn law_toml(law: &mca_core::kinetics::TimeLaw, name: &str) -> String {
    use mca_core::kinetics::TimeLaw;
    match law {
        TimeLaw::Constant(t) => format!("{name}_time = {t:.6e}\n"),
        TimeLaw::Table { ratio, time } => {
            let list = |v: &[f64], f: &dyn Fn(f64) -> String| {
                v.iter().map(|&x| f(x)).collect::<Vec<_>>().join(", ")
            };
            format!(
                "\n[material.kinetics.{name}_law]\nratio = [{}]\ntime = [{}]\n",
                list(ratio, &|x| format!("{x:.6}")),
                list(time, &|x| format!("{x:.6e}"))
            )
        }
    }
}

/// `mca calibrate --time-law table`: the stress-dependent incubation law
/// that reproduces the DIF points, checked by homogeneous runs, and what it
/// predicts for the other mode and for trapezoidal pulses, beside the
/// constant-time fit of the same data.
pub(crate) fn calibrate_table(
    name: &str,
    data: &mca_lab::calibrate::Data,
    dir: &Path,
) -> Result<(), Fail> {
    use mca_core::kinetics::TimeLaw;
    use mca_io::plot::{log_x_plot, Series};
    use mca_lab::calibrate::Mode;
    use mca_lab::timelaw::{dif_linear, pulse_threshold, time_to_strength};
    let c = data
        .calibrate_table()
        .map_err(|e| bad_input(format!("{name}: {e}")))?;
    let e = data.material.youngs_modulus;
    let q = |v: f64| format_quantity(v, Dim::Time);
    let constant = TimeLaw::Constant(c.constant.incubation_time);
    let mut report = format!("calibration of {name} with a stress-dependent incubation time\n");
    report.push_str(&format!(
        "incubation law t_inc(σ_eq/σ_c) from the {} DIF points (time at and below the first ratio, linear between, flat above the last):\n",
        mode_name(c.mode)
    ));
    if let TimeLaw::Table { ratio, time } = &c.incubation {
        for (r, t) in ratio.iter().zip(time) {
            report.push_str(&format!("  σ_eq/σ_c = {r:.4}: t_inc = {}\n", q(*t)));
        }
    }
    match &c.relaxation {
        TimeLaw::Constant(t) => {
            report.push_str(&format!("relaxation time t_rel = {} (constant)\n", q(*t)))
        }
        TimeLaw::Table { ratio, time } => {
            report.push_str("relaxation law t_rel(σ_int/Y):\n");
            for (r, t) in ratio.iter().zip(time) {
                report.push_str(&format!("  σ_int/Y = {r:.4}: t_rel = {}\n", q(*t)));
            }
        }
    }
    report.push_str(&format!(
        "breaking time t_br = {} (element size / Rayleigh wave speed)\n",
        q(c.constant.breaking_time)
    ));
    report.push_str(&format!(
        "constant-time fit of the same points, for comparison: t_inc = {}\n\n",
        q(c.constant.incubation_time)
    ));
    report.push_str("(a) homogeneous runs of the element models (periodic cell, uniaxial stress) at each DIF point:\n");
    let mut worst: f64 = 0.0;
    for (p, run) in data.dif.iter().zip(&c.runs) {
        let s = data.strength(p.mode);
        let cst = dif_linear(&constant, time_to_strength(e, s, p.strain_rate));
        let own = p.mode == c.mode;
        match run {
            Ok(d) => {
                if own {
                    worst = worst.max((d / p.dif - 1.0).abs());
                }
                report.push_str(&format!(
                    "  {} at {}: data {:.3}, table law {:.3} ({:+.1}%), constant time {:.3} ({:+.1}%){}\n",
                    mode_name(p.mode),
                    format_quantity(p.strain_rate, Dim::Rate),
                    p.dif,
                    d,
                    100.0 * (d / p.dif - 1.0),
                    cst,
                    100.0 * (cst / p.dif - 1.0),
                    if own { "" } else { " [prediction]" }
                ))
            }
            Err(err) => report.push_str(&format!(
                "  {} at {}: data {:.3}, the run failed: {err}\n",
                mode_name(p.mode),
                format_quantity(p.strain_rate, Dim::Rate),
                p.dif
            )),
        }
    }
    report.push_str(&format!(
        "  largest difference on the {} points the law was built from: {:.2}%\n\n",
        mode_name(c.mode),
        100.0 * worst
    ));
    // (b) Both modes over the range of the data.
    let (lo, hi) = rate_span(data);
    let (lo, hi) = (lo / 10.0, hi);
    let other = if c.mode == Mode::Tension {
        Mode::Compression
    } else {
        Mode::Tension
    };
    report.push_str(&format!(
        "(b) {} predicted from the {} law (homogeneous loading):\n  strain rate [1/s]  table law  constant time\n",
        mode_name(other),
        mode_name(c.mode)
    ));
    let so = data.strength(other);
    let mut r = lo;
    while r <= hi * (1.0 + 1e-9) {
        let tc = time_to_strength(e, so, r);
        report.push_str(&format!(
            "  {r:>16.3e}  {:>9.3}  {:>13.3}\n",
            dif_linear(&c.incubation, tc),
            dif_linear(&constant, tc)
        ));
        r *= 10.0;
    }
    // (c) Trapezoidal pulses.
    let (tmin, tmax) = (c.incubation.min_time(), c.incubation.max_time());
    let durations: Vec<f64> = (0..=24)
        .map(|k| 0.2 * tmin * (50.0 * tmax / tmin).powf(k as f64 / 24.0))
        .collect();
    let pulse: Vec<(f64, f64, f64)> = durations
        .iter()
        .map(|&d| {
            (
                d,
                pulse_threshold(&c.incubation, d),
                pulse_threshold(&constant, d),
            )
        })
        .collect();
    report.push_str("\n(c) trapezoidal pulse (rise and fall a quarter of the duration each): the smallest peak σ/σ_s that nucleates\n  duration          table law  constant time\n");
    for (d, a, b) in pulse.iter().step_by(4) {
        report.push_str(&format!("  {:<16}  {a:>9.3}  {b:>13.3}\n", q(*d)));
    }
    report.push('\n');
    for n in c.notes.iter().chain(&c.constant.notes) {
        report.push_str(&format!("note: {n}\n"));
    }
    let m = &data.material;
    let source: String = data
        .dif
        .iter()
        .filter(|p| p.mode == c.mode)
        .map(|p| {
            format!(
                "#   {} at {:e} 1/s: DIF {}\n",
                mode_name(p.mode),
                p.strain_rate,
                p.dif
            )
        })
        .collect();
    let block = format!(
        "# Material block from `mca calibrate --time-law table {name}`: paste it into a\n\
         # scenario. The incubation law reproduces these DIF points in homogeneous runs:\n{source}\
         # The strengths are the quasi-static ones of the data; as element-scale\n\
         # inputs they may need adjusting so that a specimen reproduces them.\n\
         [material]\nname = \"{}\"\ndensity = {}\nyoungs_modulus = {}\npoisson_ratio = {}\n\n\
         [material.fracture]\ncompressive_strength = {}\ntensile_strength = {}\n\n\
         [material.kinetics]\nbreaking_time = {:.6e}\n{}{}",
        m.name,
        m.density,
        m.youngs_modulus,
        m.poisson_ratio,
        data.compressive_strength,
        data.tensile_strength,
        c.constant.breaking_time,
        law_toml(&c.relaxation, "relaxation"),
        law_toml(&c.incubation, "incubation"),
    );
    let csv: String =
        std::iter::once("duration_s,threshold_table_law,threshold_constant_time\n".to_string())
            .chain(pulse.iter().map(|(d, a, b)| format!("{d:e},{a},{b}\n")))
            .collect();
    std::fs::create_dir_all(dir)
        .map_err(|e| failed(format!("cannot create {}: {e}", dir.display())))?;
    let write = |file: &str, bytes: &[u8]| {
        mca_io::atomic::write_atomic(&dir.join(file), bytes)
            .map_err(|e| failed(format!("cannot write {}: {e}", dir.join(file).display())))
    };
    write("material.toml", block.as_bytes())?;
    write("report.txt", report.as_bytes())?;
    write("pulse.csv", csv.as_bytes())?;
    // dif.png: data, the table law and the constant time, both modes.
    let mut series = Vec::new();
    for (mode, color, light) in [
        (Mode::Tension, [200, 40, 40], [235, 160, 160]),
        (Mode::Compression, [40, 80, 200], [160, 180, 235]),
    ] {
        let s = data.strength(mode);
        let curve = |law: &TimeLaw| -> Vec<(f64, f64)> {
            log_rates(lo, hi)
                .map(|r| (r, dif_linear(law, time_to_strength(e, s, r))))
                .collect()
        };
        let tag = if mode == c.mode { "" } else { " (predicted)" };
        series.push(Series {
            points: curve(&c.incubation),
            color,
            markers: false,
            label: format!("table law, {}{tag}", mode_name(mode)),
        });
        series.push(Series {
            points: curve(&constant),
            color: light,
            markers: false,
            label: format!("constant time, {}", mode_name(mode)),
        });
        let pts = dif_points(data, mode);
        if !pts.is_empty() {
            series.push(Series {
                points: pts,
                color,
                markers: true,
                label: format!("data, {}", mode_name(mode)),
            });
        }
    }
    log_x_plot(&dir.join("dif.png"), &series, "strain rate [1/s]", "DIF")
        .map_err(|e| failed(format!("cannot write dif.png: {e}")))?;
    let pulse_series = vec![
        Series {
            points: pulse.iter().map(|(d, a, _)| (*d, *a)).collect(),
            color: [40, 80, 200],
            markers: false,
            label: "table law".into(),
        },
        Series {
            points: pulse.iter().map(|(d, _, b)| (*d, *b)).collect(),
            color: [160, 180, 235],
            markers: false,
            label: "constant time".into(),
        },
    ];
    log_x_plot(
        &dir.join("pulse.png"),
        &pulse_series,
        "pulse duration [s]",
        "threshold peak / quasi-static strength",
    )
    .map_err(|e| failed(format!("cannot write pulse.png: {e}")))?;
    print!("{report}");
    println!(
        "material block written to {}",
        dir.join("material.toml").display()
    );
    Ok(())
}

/// `mca compare DIR... --out FILE`: the DIF curves of several sweeps on one
/// plot, each labelled by its directory name.
pub(crate) fn compare(dirs: &[std::path::PathBuf], out: &Path, force: bool) -> Result<(), Fail> {
    use mca_io::plot::{log_x_plot, Series};
    if dirs.len() < 2 {
        return Err(bad_input(format!(
            "compare needs at least two sweep directories, got {}",
            dirs.len()
        )));
    }
    if out.extension().and_then(|e| e.to_str()) != Some("png") {
        return Err(bad_input(format!(
            "--out {}: must name a .png file",
            out.display()
        )));
    }
    if out.exists() && !force {
        return Err(bad_input(format!(
            "{} exists; pass --force to replace it, or choose another --out",
            out.display()
        )));
    }
    let mut series = Vec::new();
    for (k, dir) in dirs.iter().enumerate() {
        let file = dir.join("dif.csv");
        let text = std::fs::read_to_string(&file).map_err(|e| {
            bad_input(format!(
                "{}: cannot be read ({e}); give directories written by `mca sweep`",
                file.display()
            ))
        })?;
        let mut lines = text.lines();
        let header = lines.next().unwrap_or("");
        let cols: Vec<&str> = header.split(',').collect();
        let (Some(ir), Some(id)) = (
            cols.iter().position(|c| *c == "strain_rate_per_s"),
            cols.iter().position(|c| *c == "dif"),
        ) else {
            return Err(bad_input(format!(
                "{}: has no strain_rate_per_s and dif columns",
                file.display()
            )));
        };
        let mut points = Vec::new();
        for (n, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
            match (num(ir), num(id)) {
                (Some(r), Some(d)) => points.push((r, d)),
                _ => {
                    return Err(bad_input(format!(
                        "{}:{}: `{line}` is not a row of numbers",
                        file.display(),
                        n + 2
                    )))
                }
            }
        }
        let label = dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        let color = crate::PALETTE[k % crate::PALETTE.len()];
        series.push(Series {
            points: points.clone(),
            color,
            markers: false,
            label,
        });
        series.push(Series {
            points,
            color,
            markers: true,
            label: String::new(),
        });
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| failed(format!("cannot create {}: {e}", parent.display())))?;
    }
    log_x_plot(out, &series, "strain rate [1/s]", "DIF")
        .map_err(|e| failed(format!("cannot write {}: {e}", out.display())))?;
    println!(
        "DIF curves of {} sweeps plotted to {}",
        dirs.len(),
        out.display()
    );
    Ok(())
}
