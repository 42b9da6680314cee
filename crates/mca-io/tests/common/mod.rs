//! What the laboratory tests share.

/// A sandstone-like rock (3D), the element strengths of examples/.
pub const ROCK: &str = r#"
[material]
density = "2300 kg/m3"
youngs_modulus = "15 GPa"
poisson_ratio = 0.25
friction = 0.5
[material.plasticity]
compressive_yield = "120 MPa"
tensile_yield = "12 MPa"
dilatancy = 0.1
hardening = "-2 GPa"
[material.fracture]
compressive_strength = "100 MPa"
tensile_strength = "10 MPa"
weibull_modulus = 6
seed = 7
"#;
