//! A seeded mutation fuzzer on the scenario and calibration-data readers:
//! thousands of damaged versions of the shipped files (bytes replaced,
//! lines dropped, duplicated or swapped, numbers made absurd, binary
//! garbage) must each give an error or a plan, never a panic.

use mca_io::build::{build_with, Options};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn seeds() -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut v = Vec::new();
    for dir in [
        "examples",
        "tests/scenarios",
        "tests/scenarios/bad",
        "tests/calibration/bad",
    ] {
        for e in std::fs::read_dir(root.join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                v.push(std::fs::read_to_string(p).unwrap());
            }
        }
    }
    v.sort();
    v
}

const ABSURD: &[&str] = &[
    "0",
    "-1",
    "1e300",
    "-1e300",
    "1e-300",
    "nan",
    "inf",
    "\"nan GPa\"",
    "\"1e400 Pa\"",
    "\"\"",
    "\"mm\"",
    "\"3 parsecs\"",
    "[]",
    "[1, 2]",
    "{}",
    "true",
    "\"0.000001 nm\"",
    "\"1e9 m\"",
    "99999999999999999999",
    "\"-0 s\"",
    "[[1,2,3],[4]]",
    "\"1 GPa/s\"",
];

fn mutate(rng: &mut ChaCha8Rng, text: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for _ in 0..rng.gen_range(1..4) {
        if lines.is_empty() {
            break;
        }
        let k = rng.gen_range(0..lines.len());
        match rng.gen_range(0..7) {
            0 => {
                lines.remove(k);
            }
            1 => {
                let l = lines[k].clone();
                lines.insert(k, l);
            }
            2 => {
                let j = rng.gen_range(0..lines.len());
                lines.swap(k, j);
            }
            3 => {
                if let Some(eq) = lines[k].find('=') {
                    let v = ABSURD[rng.gen_range(0..ABSURD.len())];
                    lines[k] = format!("{}= {v}", &lines[k][..eq]);
                }
            }
            4 => {
                let mut b = lines[k].clone().into_bytes();
                if !b.is_empty() {
                    let i = rng.gen_range(0..b.len());
                    b[i] = rng.gen_range(32..127);
                }
                lines[k] = String::from_utf8_lossy(&b).into_owned();
            }
            5 => {
                let l: String = (0..rng.gen_range(1..40))
                    .map(|_| rng.gen_range(0u8..=255) as char)
                    .collect();
                lines.insert(k, l);
            }
            _ => lines.truncate(k),
        }
    }
    lines.join("\n")
}

#[test]
fn mutated_inputs_never_panic() {
    let seeds = seeds();
    assert!(seeds.len() > 20);
    let mut rng = ChaCha8Rng::seed_from_u64(20261213);
    let options = Options {
        max_elements: Some(3000.0),
        ..Default::default()
    };
    let mut errors = 0;
    let cases = 5000;
    for case in 0..cases {
        let text = mutate(&mut rng, &seeds[case % seeds.len()]);
        let r = std::panic::catch_unwind(|| {
            let _ = mca_io::calibration_data::read(&text, "fuzz.toml");
            build_with(&text, "fuzz.toml", options).is_err()
        });
        match r {
            Ok(is_err) => errors += is_err as usize,
            Err(_) => panic!("case {case} panicked on:\n{text}"),
        }
    }
    // Most damaged files must be refused, each with a message.
    assert!(errors > cases / 2, "only {errors} of {cases} refused");
}
