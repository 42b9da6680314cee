//! The data file of `mca calibrate`: the standard test data a user has.
//!
//! ```toml
//! [material]
//! density = "2400 kg/m3"
//! youngs_modulus = "30 GPa"
//! poisson_ratio = 0.2
//! compressive_strength = "40 MPa"   # quasi-static
//! tensile_strength = "4 MPa"        # quasi-static
//! element_size = "1 mm"
//! # compressive_yield = "30 MPa"    # quasi-static yields, with [[yield]] points
//! # tensile_yield = "3 MPa"
//! # dilatancy = 0.1
//!
//! [[dif]]
//! mode = "tension"                  # or "compression"
//! strain_rate = "10 /s"
//! dif = 2.1
//!
//! [[yield]]
//! mode = "compression"
//! strain_rate = "100 /s"
//! stress = "45 MPa"                 # dynamic yield stress
//! ```

use crate::scenario::{parse_with, Checker, Quantity, ScenarioError};
use crate::units::Dim;
use mca_core::Material;
use mca_lab::calibrate::{Data, DifPoint, Mode, YieldPoint};
use serde::Deserialize;
use toml::Spanned;

type Q = Spanned<Quantity>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialData {
    name: Option<String>,
    density: Q,
    youngs_modulus: Q,
    poisson_ratio: Q,
    compressive_strength: Q,
    tensile_strength: Q,
    element_size: Q,
    compressive_yield: Option<Q>,
    tensile_yield: Option<Q>,
    dilatancy: Option<Q>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DifData {
    mode: Spanned<String>,
    strain_rate: Q,
    dif: Q,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct YieldData {
    mode: Spanned<String>,
    strain_rate: Q,
    stress: Q,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DataFile {
    material: Spanned<MaterialData>,
    #[serde(default)]
    dif: Vec<Spanned<DifData>>,
    #[serde(default, rename = "yield")]
    yields: Vec<Spanned<YieldData>>,
}

/// Read and validate a calibration data file.
pub fn read(text: &str, file: &str) -> Result<Data, ScenarioError> {
    let df: DataFile = parse_with(text, file)?;
    let mut c = Checker::new(text);
    let m = df.material.get_ref();
    let pos = |v: f64| v > 0.0;
    let p = "must be positive";
    let (density, young, nu) = c.elastic(&m.density, &m.youngs_modulus, &m.poisson_ratio);
    let sc = c.bounded(
        &m.compressive_strength,
        "material.compressive_strength",
        Dim::Pressure,
        pos,
        p,
    );
    let st = c.bounded(
        &m.tensile_strength,
        "material.tensile_strength",
        Dim::Pressure,
        pos,
        p,
    );
    let d = c.bounded(
        &m.element_size,
        "material.element_size",
        Dim::Length,
        pos,
        p,
    );
    let lam = c.optional(
        &m.dilatancy,
        "material.dilatancy",
        Dim::Dimensionless,
        0.0,
        |v| v > -3.0 && v < 3.0,
        "must be between -3 and 3",
    );
    let yields = match (&m.compressive_yield, &m.tensile_yield) {
        (Some(a), Some(b)) => {
            match (
                c.bounded(a, "material.compressive_yield", Dim::Pressure, pos, p),
                c.bounded(b, "material.tensile_yield", Dim::Pressure, pos, p),
            ) {
                (Some(a), Some(b)) => Some((a, b)),
                _ => None,
            }
        }
        (None, None) => None,
        _ => {
            c.problem(
                df.material.span(),
                "material",
                "give both `compressive_yield` and `tensile_yield`, or neither".into(),
            );
            None
        }
    };
    let mode = |c: &mut Checker, s: &Spanned<String>, key: &str| -> Option<Mode> {
        c.choice(s, key, &["tension", "compression"]).map(|m| {
            if m == "tension" {
                Mode::Tension
            } else {
                Mode::Compression
            }
        })
    };
    let mut dif = Vec::new();
    for (k, pt) in df.dif.iter().enumerate() {
        let pt = pt.get_ref();
        let key = |f: &str| format!("dif[{k}].{f}");
        let md = mode(&mut c, &pt.mode, &key("mode"));
        let r = c.bounded(
            &pt.strain_rate,
            &key("strain_rate"),
            Dim::Rate,
            pos,
            "must be a positive strain rate",
        );
        let v = c.bounded(
            &pt.dif,
            &key("dif"),
            Dim::Dimensionless,
            |v| v >= 0.5,
            "must be at least 0.5 (a dynamic strength over the quasi-static one)",
        );
        if let (Some(mode), Some(strain_rate), Some(dif_v)) = (md, r, v) {
            dif.push(DifPoint {
                mode,
                strain_rate,
                dif: dif_v,
            });
        }
    }
    let mut ys = Vec::new();
    for (k, pt) in df.yields.iter().enumerate() {
        let pt = pt.get_ref();
        let key = |f: &str| format!("yield[{k}].{f}");
        let md = mode(&mut c, &pt.mode, &key("mode"));
        let r = c.bounded(
            &pt.strain_rate,
            &key("strain_rate"),
            Dim::Rate,
            pos,
            "must be a positive strain rate",
        );
        let v = c.bounded(&pt.stress, &key("stress"), Dim::Pressure, pos, p);
        if let (Some(mode), Some(strain_rate), Some(stress)) = (md, r, v) {
            ys.push(YieldPoint {
                mode,
                strain_rate,
                stress,
            });
        }
    }
    if df.dif.is_empty() && df.yields.is_empty() {
        c.problem(
            0..0,
            "dif",
            "no data points: give at least one [[dif]] (strain rate, DIF) point".into(),
        );
    }
    if !df.yields.is_empty() && m.compressive_yield.is_none() {
        c.problem(
            df.material.span(),
            "material.compressive_yield",
            "[[yield]] points need the quasi-static `compressive_yield` and `tensile_yield`".into(),
        );
    }
    if let (Some(sc), Some(st)) = (sc, st) {
        if sc < st {
            c.bad_value(
                m.compressive_strength.span(),
                "material.compressive_strength",
                m.compressive_strength.get_ref().to_string(),
                "must not be below tensile_strength".into(),
            );
        }
    }
    c.finish(file)?;
    Ok(Data {
        material: Material {
            name: m.name.clone().unwrap_or_else(|| "material".into()),
            density: density.unwrap(),
            youngs_modulus: young.unwrap(),
            poisson_ratio: nu.unwrap(),
            plasticity: None,
            fracture: None,
            friction: 0.5,
            kinetics: None,
        },
        compressive_strength: sc.unwrap(),
        tensile_strength: st.unwrap(),
        element_size: d.unwrap(),
        yield_stress: yields,
        dilatancy: lam.unwrap(),
        dif,
        yields: ys,
    })
}
