//! Physical quantities at the boundary between scenario files and the SI core.
//!
//! The simulation core works in SI units held in `f64`. Scenario files may
//! give a quantity either as a plain number (taken as SI) or as a string with
//! a unit, e.g. `"30 GPa"` or `"0.5 mm/us"`. [`parse_quantity`] turns such a
//! string into an SI value, checking that the unit measures the expected
//! [`Dim`]; [`format_quantity`] goes the other way for messages and reports.
//!
//! Unit spelling rules:
//! * units are case-sensitive (`MPa` is not `mPa`);
//! * the micro prefix may be written `u`, `µ` (U+00B5) or `μ` (U+03BC);
//! * `^` before an exponent is optional (`kg/m^3` = `kg/m3`, `s^-1` = `s-1`);
//! * whitespace between the number and the unit is optional.

use std::fmt;

/// What a quantity measures; decides which units are accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    /// A pure number (ratio, coefficient); accepts no unit or `%`.
    Dimensionless,
    /// Length, SI unit m.
    Length,
    /// Time, SI unit s.
    Time,
    /// Pressure or stress (also elastic moduli), SI unit Pa.
    Pressure,
    /// Mass density, SI unit kg/m3.
    Density,
    /// Velocity, SI unit m/s.
    Velocity,
    /// Rate (e.g. strain rate), SI unit 1/s.
    Rate,
    /// Force, SI unit N.
    Force,
    /// Energy, SI unit J.
    Energy,
    /// Mass, SI unit kg.
    Mass,
    /// Area, SI unit m2.
    Area,
    /// Acceleration, SI unit m/s2.
    Acceleration,
}

impl Dim {
    /// Every dimension, in declaration order.
    pub const ALL: [Dim; 12] = [
        Dim::Dimensionless,
        Dim::Length,
        Dim::Time,
        Dim::Pressure,
        Dim::Density,
        Dim::Velocity,
        Dim::Rate,
        Dim::Force,
        Dim::Energy,
        Dim::Mass,
        Dim::Area,
        Dim::Acceleration,
    ];

    /// The SI unit in which the core stores values of this dimension
    /// (`""` for [`Dim::Dimensionless`]).
    pub fn si_unit(self) -> &'static str {
        match self {
            Dim::Dimensionless => "",
            Dim::Length => "m",
            Dim::Time => "s",
            Dim::Pressure => "Pa",
            Dim::Density => "kg/m3",
            Dim::Velocity => "m/s",
            Dim::Rate => "1/s",
            Dim::Force => "N",
            Dim::Energy => "J",
            Dim::Mass => "kg",
            Dim::Area => "m2",
            Dim::Acceleration => "m/s2",
        }
    }

    /// Example spellings for error messages, e.g. for [`Dim::Pressure`]:
    /// `"30 GPa", "40 MPa" or a number in Pa`.
    pub fn examples(self) -> &'static str {
        match self {
            Dim::Dimensionless => "\"0.25\", \"20 %\" or a plain number",
            Dim::Length => "\"2 mm\", \"0.5 m\" or a number in m",
            Dim::Time => "\"1 us\", \"2.5 ms\" or a number in s",
            Dim::Pressure => "\"30 GPa\", \"40 MPa\" or a number in Pa",
            Dim::Density => "\"2400 kg/m3\", \"2.4 g/cm3\" or a number in kg/m3",
            Dim::Velocity => "\"5 m/s\", \"0.5 mm/us\" or a number in m/s",
            Dim::Rate => "\"100 /s\", \"1e3 1/s\" or a number in 1/s",
            Dim::Force => "\"10 kN\", \"5 N\" or a number in N",
            Dim::Energy => "\"1 J\", \"5 mJ\" or a number in J",
            Dim::Mass => "\"2 g\", \"1.5 kg\" or a number in kg",
            Dim::Area => "\"1 mm2\", \"2 cm^2\" or a number in m2",
            Dim::Acceleration => "\"9.81 m/s2\" or a number in m/s2",
        }
    }

    /// Lower-case name of the dimension, e.g. `"pressure"`.
    pub fn name(self) -> &'static str {
        match self {
            Dim::Dimensionless => "dimensionless number",
            Dim::Length => "length",
            Dim::Time => "time",
            Dim::Pressure => "pressure",
            Dim::Density => "density",
            Dim::Velocity => "velocity",
            Dim::Rate => "rate",
            Dim::Force => "force",
            Dim::Energy => "energy",
            Dim::Mass => "mass",
            Dim::Area => "area",
            Dim::Acceleration => "acceleration",
        }
    }

    /// The accepted unit spellings for this dimension, in canonical ASCII
    /// form (`""` stands for "no unit"). Variants with `µ`/`μ` for `u` and
    /// with `^` before exponents are accepted as well.
    pub fn accepted_units(self) -> Vec<&'static str> {
        UNITS
            .iter()
            .filter(|u| u.dim == self)
            .map(|u| u.symbol)
            .collect()
    }

    /// The name with an indefinite article, e.g. `"a pressure"`.
    fn with_article(self) -> String {
        let name = self.name();
        let article = if name.starts_with(['a', 'e', 'i', 'o', 'u']) {
            "an"
        } else {
            "a"
        };
        format!("{article} {name}")
    }

    /// Human-readable list of accepted units, e.g. `"Pa, kPa, MPa, GPa"`.
    fn units_list(self) -> String {
        self.accepted_units()
            .iter()
            .map(|s| if s.is_empty() { "(none)" } else { s })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error from parsing a quantity; the Display text must say the offending
/// text, what was expected, and list allowed units for that Dim.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UnitError {
    /// The text was empty or only whitespace.
    #[error(
        "empty quantity {text:?}; expected {} such as {} (accepted units: {})",
        .expected.with_article(), .expected.examples(), .expected.units_list()
    )]
    Empty {
        /// The offending text.
        text: String,
        /// The dimension that was expected.
        expected: Dim,
    },
    /// The text does not start with a number.
    #[error(
        "{text:?} does not start with a number; expected {} such as {} (accepted units: {})",
        .expected.with_article(), .expected.examples(), .expected.units_list()
    )]
    NotANumber {
        /// The offending text.
        text: String,
        /// The dimension that was expected.
        expected: Dim,
    },
    /// The number is infinite or NaN, or overflows `f64` (possibly after
    /// conversion to SI).
    #[error(
        "{text:?} is not a finite number; expected {} such as {} (accepted units: {})",
        .expected.with_article(), .expected.examples(), .expected.units_list()
    )]
    NonFinite {
        /// The offending text.
        text: String,
        /// The dimension that was expected.
        expected: Dim,
    },
    /// A string with a number but no unit, for a dimensional quantity.
    #[error(
        "{text:?} has no unit; expected {} such as {} (accepted units: {}); \
         a value without unit must be a plain number in {}, not a string",
        .expected.with_article(), .expected.examples(), .expected.units_list(),
        .expected.si_unit()
    )]
    MissingUnit {
        /// The offending text.
        text: String,
        /// The dimension that was expected.
        expected: Dim,
    },
    /// A known unit that measures a different dimension.
    #[error(
        "{text:?}: unit {unit:?} measures {}, but {} is expected such as {} (accepted units: {})",
        .found.name(), .expected.with_article(), .expected.examples(), .expected.units_list()
    )]
    WrongDimension {
        /// The offending text.
        text: String,
        /// The unit as written.
        unit: String,
        /// The dimension the unit measures.
        found: Dim,
        /// The dimension that was expected.
        expected: Dim,
    },
    /// A unit that is not known at all.
    #[error(
        "{text:?}: unknown unit {unit:?} for {}; accepted units: {} (e.g. {})",
        .expected.with_article(), .expected.units_list(), .expected.examples()
    )]
    UnknownUnit {
        /// The offending text.
        text: String,
        /// The unit as written.
        unit: String,
        /// The dimension that was expected.
        expected: Dim,
    },
}

/// One accepted unit spelling.
struct Unit {
    /// Canonical ASCII spelling (after normalisation: `u` for micro, no `^`).
    symbol: &'static str,
    /// What it measures.
    dim: Dim,
    /// Multiply by this to get SI.
    factor: f64,
    /// Whether [`format_quantity`] may choose this unit.
    display: bool,
}

/// Shorthand constructor for the table.
const fn u(symbol: &'static str, dim: Dim, factor: f64, display: bool) -> Unit {
    Unit {
        symbol,
        dim,
        factor,
        display,
    }
}

/// Every accepted unit. Within one dimension, display units are listed in
/// increasing order of factor. Symbols are unique across the table.
const UNITS: &[Unit] = &[
    u("", Dim::Dimensionless, 1.0, true),
    u("%", Dim::Dimensionless, 0.01, false),
    // Length
    u("nm", Dim::Length, 1e-9, true),
    u("um", Dim::Length, 1e-6, true),
    u("mm", Dim::Length, 1e-3, true),
    u("cm", Dim::Length, 1e-2, false),
    u("m", Dim::Length, 1.0, true),
    u("km", Dim::Length, 1e3, true),
    // Time
    u("ns", Dim::Time, 1e-9, true),
    u("us", Dim::Time, 1e-6, true),
    u("ms", Dim::Time, 1e-3, true),
    u("s", Dim::Time, 1.0, true),
    u("min", Dim::Time, 60.0, false),
    u("h", Dim::Time, 3600.0, false),
    // Pressure
    u("Pa", Dim::Pressure, 1.0, true),
    u("kPa", Dim::Pressure, 1e3, true),
    u("MPa", Dim::Pressure, 1e6, true),
    u("GPa", Dim::Pressure, 1e9, true),
    // Density
    u("kg/m3", Dim::Density, 1.0, true),
    u("g/cm3", Dim::Density, 1e3, false),
    // Velocity
    u("mm/s", Dim::Velocity, 1e-3, true),
    u("cm/s", Dim::Velocity, 1e-2, false),
    u("m/s", Dim::Velocity, 1.0, true),
    u("km/h", Dim::Velocity, 1.0 / 3.6, false),
    u("km/s", Dim::Velocity, 1e3, true),
    u("mm/us", Dim::Velocity, 1e3, false),
    u("m/ms", Dim::Velocity, 1e3, false),
    // Rate
    u("1/s", Dim::Rate, 1.0, true),
    u("/s", Dim::Rate, 1.0, false),
    u("s-1", Dim::Rate, 1.0, false),
    u("1/ms", Dim::Rate, 1e3, false),
    u("/ms", Dim::Rate, 1e3, false),
    u("1/us", Dim::Rate, 1e6, false),
    u("/us", Dim::Rate, 1e6, false),
    u("us-1", Dim::Rate, 1e6, false),
    // Force
    u("nN", Dim::Force, 1e-9, true),
    u("uN", Dim::Force, 1e-6, true),
    u("mN", Dim::Force, 1e-3, true),
    u("N", Dim::Force, 1.0, true),
    u("kN", Dim::Force, 1e3, true),
    u("MN", Dim::Force, 1e6, true),
    // Energy
    u("nJ", Dim::Energy, 1e-9, true),
    u("uJ", Dim::Energy, 1e-6, true),
    u("mJ", Dim::Energy, 1e-3, true),
    u("J", Dim::Energy, 1.0, true),
    u("kJ", Dim::Energy, 1e3, true),
    u("MJ", Dim::Energy, 1e6, true),
    // Mass
    u("ng", Dim::Mass, 1e-12, true),
    u("ug", Dim::Mass, 1e-9, true),
    u("mg", Dim::Mass, 1e-6, true),
    u("g", Dim::Mass, 1e-3, true),
    u("kg", Dim::Mass, 1.0, true),
    // Area
    u("um2", Dim::Area, 1e-12, true),
    u("mm2", Dim::Area, 1e-6, true),
    u("cm2", Dim::Area, 1e-4, false),
    u("m2", Dim::Area, 1.0, true),
    // Acceleration
    u("mm/s2", Dim::Acceleration, 1e-3, false),
    u("cm/s2", Dim::Acceleration, 1e-2, false),
    u("m/s2", Dim::Acceleration, 1.0, true),
];

/// Normalise a unit as written: micro signs become `u`, `^` is dropped.
fn normalize_unit(unit: &str) -> String {
    unit.chars()
        .filter(|&c| c != '^')
        .map(|c| match c {
            '\u{00B5}' | '\u{03BC}' => 'u',
            other => other,
        })
        .collect()
}

/// Length in bytes of the leading decimal number in `s` (sign, digits,
/// optional fraction, optional exponent), or 0 if there is none.
fn number_prefix_len(s: &str) -> usize {
    let b = s.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
        i += 1;
    }
    let int_start = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    let mut digits = i - int_start;
    if i < b.len() && b[i] == b'.' {
        let frac_start = i + 1;
        let mut j = frac_start;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        digits += j - frac_start;
        i = j;
    }
    if digits == 0 {
        return 0;
    }
    // Exponent only if followed by at least one digit.
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
            j += 1;
        }
        let exp_start = j;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        if j > exp_start {
            i = j;
        }
    }
    i
}

/// Whether `s` starts with a spelling of infinity or NaN (as Rust's `f64`
/// parser would accept it), optionally signed.
fn starts_with_non_finite_word(s: &str) -> bool {
    let t = s.strip_prefix(['+', '-']).unwrap_or(s);
    let word: String = t
        .chars()
        .take_while(|c| c.is_ascii_alphabetic())
        .collect::<String>()
        .to_ascii_lowercase();
    matches!(word.as_str(), "inf" | "infinity" | "nan")
}

/// Parse a quantity written as a number followed by a unit (e.g. `"30 GPa"`,
/// `"0.5 mm/us"`, `"20 %"`) and return its value in SI units.
///
/// A unit is required unless `dim` is [`Dim::Dimensionless`]: a bare number
/// belongs in the scenario file as a plain (TOML) number, which is taken as
/// SI by the caller. Non-finite values are rejected.
pub fn parse_quantity(text: &str, dim: Dim) -> Result<f64, UnitError> {
    let owned = || text.to_string();
    let s = text.trim();
    if s.is_empty() {
        return Err(UnitError::Empty {
            text: owned(),
            expected: dim,
        });
    }
    let n = number_prefix_len(s);
    if n == 0 {
        return Err(if starts_with_non_finite_word(s) {
            UnitError::NonFinite {
                text: owned(),
                expected: dim,
            }
        } else {
            UnitError::NotANumber {
                text: owned(),
                expected: dim,
            }
        });
    }
    let number: f64 = s[..n].parse().map_err(|_| UnitError::NotANumber {
        text: owned(),
        expected: dim,
    })?;
    if !number.is_finite() {
        return Err(UnitError::NonFinite {
            text: owned(),
            expected: dim,
        });
    }
    let unit_written = s[n..].trim_start();
    if unit_written.is_empty() && dim != Dim::Dimensionless {
        return Err(UnitError::MissingUnit {
            text: owned(),
            expected: dim,
        });
    }
    let unit = normalize_unit(unit_written);
    let Some(entry) = UNITS.iter().find(|u| u.symbol == unit) else {
        return Err(UnitError::UnknownUnit {
            text: owned(),
            unit: unit_written.to_string(),
            expected: dim,
        });
    };
    if entry.dim != dim {
        return Err(UnitError::WrongDimension {
            text: owned(),
            unit: unit_written.to_string(),
            found: entry.dim,
            expected: dim,
        });
    }
    let value = number * entry.factor;
    if !value.is_finite() {
        return Err(UnitError::NonFinite {
            text: owned(),
            expected: dim,
        });
    }
    Ok(value)
}

/// Format an SI value with a sensible unit for humans, e.g. 3.0e10 Pa ->
/// "30 GPa", 1e-6 s -> "1 us", 0.002 m -> "2 mm". Up to 4 significant
/// digits, no trailing zeros.
///
/// The unit is the largest display unit of `dim` in which the value is at
/// least 1 (the smallest one for tiny values). Numbers of magnitude 1e6 or
/// more, or below 1e-3, in the chosen unit use exponent notation (`"1e6
/// 1/s"`). The output is accepted by [`parse_quantity`]. Zero is written in
/// the SI unit; non-finite values are written as `inf`/`-inf`/`NaN`.
pub fn format_quantity(value: f64, dim: Dim) -> String {
    let with_unit = |num: String, unit: &str| {
        if unit.is_empty() {
            num
        } else {
            format!("{num} {unit}")
        }
    };
    if !value.is_finite() || value == 0.0 {
        // `0.0` and `-0.0` both print as "0"/"-0"; normalise to "0".
        let num = if value == 0.0 {
            "0".to_string()
        } else {
            value.to_string()
        };
        return with_unit(num, dim.si_unit());
    }
    // Round to 4 significant digits first, so that e.g. 999.96 MPa picks GPa.
    let rounded: f64 = format!("{value:.3e}").parse().unwrap_or(value);
    let mag = rounded.abs();
    let units: Vec<&Unit> = UNITS.iter().filter(|u| u.dim == dim && u.display).collect();
    let unit = units
        .iter()
        .rev()
        .find(|u| mag >= u.factor)
        .or_else(|| units.first())
        .expect("every dimension has a display unit");
    with_unit(format_significant(rounded / unit.factor), unit.symbol)
}

/// Format `x` (finite, non-zero) with at most 4 significant digits and no
/// trailing zeros.
fn format_significant(x: f64) -> String {
    let mag = x.abs();
    if !(1e-3..1e6).contains(&mag) {
        // Exponent notation: "1.234e-6"; Rust's `{:e}` drops trailing zeros
        // only for the shortest form, so round first and print shortest.
        let r: f64 = format!("{x:.3e}").parse().unwrap_or(x);
        return format!("{r:e}");
    }
    let exponent = mag.log10().floor() as i32;
    let decimals = (3 - exponent).max(0) as usize;
    let s = format!("{x:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative comparison for parsed values.
    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
    }

    fn ok(text: &str, dim: Dim, expected: f64) {
        match parse_quantity(text, dim) {
            Ok(v) => assert!(close(v, expected), "{text:?}: got {v}, expected {expected}"),
            Err(e) => panic!("{text:?} as {dim}: unexpected error: {e}"),
        }
    }

    fn err(text: &str, dim: Dim) -> UnitError {
        match parse_quantity(text, dim) {
            Ok(v) => panic!("{text:?} as {dim}: expected an error, got {v}"),
            Err(e) => e,
        }
    }

    #[test]
    fn accepts_pressure() {
        ok("30 GPa", Dim::Pressure, 30e9);
        ok("30GPa", Dim::Pressure, 30e9);
        ok("40 MPa", Dim::Pressure, 40e6);
        ok("5 kPa", Dim::Pressure, 5e3);
        ok("101325 Pa", Dim::Pressure, 101325.0);
        ok("  30 GPa\t", Dim::Pressure, 30e9);
        ok("-2.5e-1 GPa", Dim::Pressure, -0.25e9);
        ok("+1 MPa", Dim::Pressure, 1e6);
    }

    #[test]
    fn accepts_length() {
        ok("2 mm", Dim::Length, 2e-3);
        ok("3 nm", Dim::Length, 3e-9);
        ok("4 um", Dim::Length, 4e-6);
        ok("4 µm", Dim::Length, 4e-6);
        ok("4 μm", Dim::Length, 4e-6);
        ok("5 cm", Dim::Length, 5e-2);
        ok("1.5 m", Dim::Length, 1.5);
        ok("2 km", Dim::Length, 2e3);
        ok(".5 mm", Dim::Length, 5e-4);
        ok("5. mm", Dim::Length, 5e-3);
    }

    #[test]
    fn accepts_time() {
        ok("1 us", Dim::Time, 1e-6);
        ok("1 µs", Dim::Time, 1e-6); // U+00B5 MICRO SIGN
        ok("25 μs", Dim::Time, 25e-6); // U+03BC GREEK SMALL LETTER MU
        ok("1\u{00B5}s", Dim::Time, 1e-6);
        ok("7 ns", Dim::Time, 7e-9);
        ok("2.5 ms", Dim::Time, 2.5e-3);
        ok("3 s", Dim::Time, 3.0);
        ok("2 min", Dim::Time, 120.0);
        ok("1 h", Dim::Time, 3600.0);
    }

    #[test]
    fn accepts_rate() {
        ok("100 /s", Dim::Rate, 100.0);
        ok("100/s", Dim::Rate, 100.0);
        ok("100 1/s", Dim::Rate, 100.0);
        ok("100 s^-1", Dim::Rate, 100.0);
        ok("100 s-1", Dim::Rate, 100.0);
        ok("1e3 /s", Dim::Rate, 1e3);
        ok("1E3 /s", Dim::Rate, 1e3);
        ok("2 /ms", Dim::Rate, 2e3);
        ok("2 1/ms", Dim::Rate, 2e3);
        ok("3 /us", Dim::Rate, 3e6);
        ok("3 1/µs", Dim::Rate, 3e6);
        ok("3 us^-1", Dim::Rate, 3e6);
    }

    #[test]
    fn accepts_density_velocity_and_others() {
        ok("2400 kg/m3", Dim::Density, 2400.0);
        ok("2400 kg/m^3", Dim::Density, 2400.0);
        ok("2.4 g/cm3", Dim::Density, 2400.0);
        ok("2.4 g/cm^3", Dim::Density, 2400.0);
        ok("5 m/s", Dim::Velocity, 5.0);
        ok("0.5 mm/us", Dim::Velocity, 500.0);
        ok("0.5 mm/μs", Dim::Velocity, 500.0);
        ok("3 km/s", Dim::Velocity, 3000.0);
        ok("20 mm/s", Dim::Velocity, 0.02);
        ok("36 km/h", Dim::Velocity, 10.0);
        ok("10 kN", Dim::Force, 1e4);
        ok("3 mN", Dim::Force, 3e-3);
        ok("1 N", Dim::Force, 1.0);
        ok("1 J", Dim::Energy, 1.0);
        ok("5 mJ", Dim::Energy, 5e-3);
        ok("2 MJ", Dim::Energy, 2e6);
        ok("2 g", Dim::Mass, 2e-3);
        ok("1.5 kg", Dim::Mass, 1.5);
        ok("3 mg", Dim::Mass, 3e-6);
        ok("1 mm2", Dim::Area, 1e-6);
        ok("1 mm^2", Dim::Area, 1e-6);
        ok("2 cm2", Dim::Area, 2e-4);
        ok("3 m^2", Dim::Area, 3.0);
        ok("9.81 m/s2", Dim::Acceleration, 9.81);
        ok("9.81 m/s^2", Dim::Acceleration, 9.81);
    }

    #[test]
    fn accepts_dimensionless() {
        ok("0.2", Dim::Dimensionless, 0.2);
        ok(" 0.2 ", Dim::Dimensionless, 0.2);
        ok("20 %", Dim::Dimensionless, 0.2);
        ok("20%", Dim::Dimensionless, 0.2);
        ok("1e-3", Dim::Dimensionless, 1e-3);
    }

    #[test]
    fn rejects_empty() {
        let e = err("", Dim::Pressure);
        assert_eq!(
            e,
            UnitError::Empty {
                text: String::new(),
                expected: Dim::Pressure
            }
        );
        assert_eq!(
            e.to_string(),
            "empty quantity \"\"; expected a pressure such as \"30 GPa\", \"40 MPa\" or a \
             number in Pa (accepted units: Pa, kPa, MPa, GPa)"
        );
        assert!(matches!(err("   ", Dim::Length), UnitError::Empty { .. }));
        assert!(matches!(
            err("", Dim::Dimensionless),
            UnitError::Empty { .. }
        ));
    }

    #[test]
    fn rejects_missing_unit_for_dimensional_string() {
        let e = err("30", Dim::Pressure);
        assert!(matches!(e, UnitError::MissingUnit { .. }));
        assert_eq!(
            e.to_string(),
            "\"30\" has no unit; expected a pressure such as \"30 GPa\", \"40 MPa\" or a \
             number in Pa (accepted units: Pa, kPa, MPa, GPa); a value without unit must be \
             a plain number in Pa, not a string"
        );
        for d in Dim::ALL.iter().filter(|&&d| d != Dim::Dimensionless) {
            assert!(
                matches!(err(" 1.5 ", *d), UnitError::MissingUnit { .. }),
                "{d}"
            );
        }
    }

    #[test]
    fn rejects_non_finite() {
        for t in ["inf", "-inf", "+Infinity", "NaN", "nan GPa", "inf Pa"] {
            assert!(
                matches!(err(t, Dim::Pressure), UnitError::NonFinite { .. }),
                "{t}"
            );
        }
        assert!(matches!(
            err("nan", Dim::Dimensionless),
            UnitError::NonFinite { .. }
        ));
        let e = err("1e400", Dim::Dimensionless);
        assert_eq!(
            e.to_string(),
            "\"1e400\" is not a finite number; expected a dimensionless number such as \
             \"0.25\", \"20 %\" or a plain number (accepted units: (none), %)"
        );
        assert!(matches!(
            err("1e400 Pa", Dim::Pressure),
            UnitError::NonFinite { .. }
        ));
        // Finite number that overflows on conversion to SI.
        assert!(matches!(
            err("1e300 GPa", Dim::Pressure),
            UnitError::NonFinite { .. }
        ));
    }

    #[test]
    fn rejects_not_a_number() {
        for t in ["GPa", "abc", "- 3 GPa", ". mm", "e5 Pa", "thirty GPa"] {
            assert!(
                matches!(err(t, Dim::Pressure), UnitError::NotANumber { .. }),
                "{t}"
            );
        }
        assert_eq!(
            err("fast", Dim::Velocity).to_string(),
            "\"fast\" does not start with a number; expected a velocity such as \"5 m/s\", \
             \"0.5 mm/us\" or a number in m/s (accepted units: mm/s, cm/s, m/s, km/h, km/s, \
             mm/us, m/ms)"
        );
    }

    #[test]
    fn rejects_wrong_dimension() {
        let e = err("3 mm", Dim::Pressure);
        assert_eq!(
            e,
            UnitError::WrongDimension {
                text: "3 mm".into(),
                unit: "mm".into(),
                found: Dim::Length,
                expected: Dim::Pressure,
            }
        );
        assert_eq!(
            e.to_string(),
            "\"3 mm\": unit \"mm\" measures length, but a pressure is expected such as \
             \"30 GPa\", \"40 MPa\" or a number in Pa (accepted units: Pa, kPa, MPa, GPa)"
        );
        assert!(matches!(
            err("20 %", Dim::Length),
            UnitError::WrongDimension {
                found: Dim::Dimensionless,
                ..
            }
        ));
        assert!(matches!(
            err("2 mm", Dim::Dimensionless),
            UnitError::WrongDimension {
                found: Dim::Length,
                ..
            }
        ));
        assert!(matches!(
            err("1 ms", Dim::Length),
            UnitError::WrongDimension {
                found: Dim::Time,
                ..
            }
        ));
        assert!(matches!(
            err("5 m/s", Dim::Rate),
            UnitError::WrongDimension {
                found: Dim::Velocity,
                ..
            }
        ));
        assert!(matches!(
            err("2 g", Dim::Density),
            UnitError::WrongDimension {
                found: Dim::Mass,
                ..
            }
        ));
        assert!(err("1 mm2", Dim::Length)
            .to_string()
            .contains("measures area, but a length is expected"),);
    }

    #[test]
    fn rejects_unknown_unit() {
        let e = err("30 Gpa", Dim::Pressure);
        assert_eq!(
            e,
            UnitError::UnknownUnit {
                text: "30 Gpa".into(),
                unit: "Gpa".into(),
                expected: Dim::Pressure,
            }
        );
        assert_eq!(
            e.to_string(),
            "\"30 Gpa\": unknown unit \"Gpa\" for a pressure; accepted units: Pa, kPa, MPa, \
             GPa (e.g. \"30 GPa\", \"40 MPa\" or a number in Pa)"
        );
        // Case matters: mPa is not MPa.
        assert!(matches!(
            err("3 mPa", Dim::Pressure),
            UnitError::UnknownUnit { .. }
        ));
        assert!(matches!(
            err("3 kg / m3", Dim::Density),
            UnitError::UnknownUnit { .. }
        ));
        assert!(matches!(
            err("3 furlongs", Dim::Length),
            UnitError::UnknownUnit { .. }
        ));
        assert!(err("0.2 x", Dim::Dimensionless)
            .to_string()
            .contains("accepted units: (none), %"));
        assert!(err("3 MM", Dim::Length)
            .to_string()
            .contains("accepted units: nm, um, mm, cm, m, km"));
    }

    #[test]
    fn unit_table_is_consistent() {
        for (i, a) in UNITS.iter().enumerate() {
            assert_eq!(
                normalize_unit(a.symbol),
                a.symbol,
                "{} not canonical",
                a.symbol
            );
            for b in &UNITS[i + 1..] {
                assert_ne!(a.symbol, b.symbol, "duplicate unit symbol");
            }
        }
        for d in Dim::ALL {
            assert!(d.accepted_units().contains(&d.si_unit()), "{d}");
            let si = UNITS
                .iter()
                .find(|u| u.symbol == d.si_unit())
                .expect("SI unit in table");
            assert_eq!(si.factor, 1.0, "{d}");
            let display: Vec<f64> = UNITS
                .iter()
                .filter(|u| u.dim == d && u.display)
                .map(|u| u.factor)
                .collect();
            assert!(!display.is_empty(), "{d}");
            assert!(display.windows(2).all(|w| w[0] < w[1]), "{d}");
        }
    }

    #[test]
    fn examples_parse() {
        // Every quoted example in `examples()` must itself parse.
        for d in Dim::ALL {
            for ex in d.examples().split('"').skip(1).step_by(2) {
                assert!(parse_quantity(ex, d).is_ok(), "{d}: {ex}");
            }
        }
    }

    #[test]
    fn formats_quantities() {
        assert_eq!(format_quantity(3.0e10, Dim::Pressure), "30 GPa");
        assert_eq!(format_quantity(4.0e7, Dim::Pressure), "40 MPa");
        assert_eq!(format_quantity(101325.0, Dim::Pressure), "101.3 kPa");
        assert_eq!(format_quantity(5.0, Dim::Pressure), "5 Pa");
        assert_eq!(format_quantity(0.5, Dim::Pressure), "0.5 Pa");
        assert_eq!(format_quantity(2.5e12, Dim::Pressure), "2500 GPa");
        assert_eq!(format_quantity(1e-6, Dim::Time), "1 us");
        assert_eq!(format_quantity(2.5e-9, Dim::Time), "2.5 ns");
        assert_eq!(format_quantity(1.23456e-3, Dim::Time), "1.235 ms");
        assert_eq!(format_quantity(0.002, Dim::Length), "2 mm");
        assert_eq!(format_quantity(-0.002, Dim::Length), "-2 mm");
        assert_eq!(format_quantity(1.0, Dim::Length), "1 m");
        assert_eq!(format_quantity(1500.0, Dim::Length), "1.5 km");
        assert_eq!(format_quantity(2400.0, Dim::Density), "2400 kg/m3");
        assert_eq!(format_quantity(5000.0, Dim::Velocity), "5 km/s");
        assert_eq!(format_quantity(1e6, Dim::Rate), "1e6 1/s");
        assert_eq!(format_quantity(100.0, Dim::Rate), "100 1/s");
        assert_eq!(format_quantity(1e-6, Dim::Area), "1 mm2");
        assert_eq!(format_quantity(9.81, Dim::Acceleration), "9.81 m/s2");
        assert_eq!(format_quantity(0.2, Dim::Dimensionless), "0.2");
        assert_eq!(format_quantity(0.0, Dim::Pressure), "0 Pa");
        assert_eq!(format_quantity(-0.0, Dim::Length), "0 m");
        assert_eq!(format_quantity(f64::INFINITY, Dim::Pressure), "inf Pa");
        // Rounding to 4 significant digits may move to the next unit.
        assert_eq!(format_quantity(999.96e6, Dim::Pressure), "1 GPa");
        assert_eq!(format_quantity(999.94e6, Dim::Pressure), "999.9 MPa");
        // Values below the smallest unit use exponent notation.
        assert_eq!(format_quantity(1.234e-15, Dim::Length), "1.234e-6 nm");
        assert_eq!(format_quantity(5e-10, Dim::Length), "0.5 nm");
    }

    #[test]
    fn format_then_parse_round_trips() {
        let values = [
            3.0e10, 1.2345e-7, 0.002, 2400.0, -17.5, 1e-20, 1e20, 123456.0, 0.5,
        ];
        for d in Dim::ALL {
            for &v in &values {
                let s = format_quantity(v, d);
                let back = parse_quantity(&s, d).unwrap_or_else(|e| panic!("{s}: {e}"));
                assert!(
                    (back - v).abs() <= 5e-4 * v.abs(),
                    "{d}: {v} -> {s} -> {back}"
                );
            }
        }
    }
}
