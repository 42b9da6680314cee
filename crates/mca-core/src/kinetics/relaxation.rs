//! Finite-time relaxation of local stresses (spec K1, ramp-exact form).
//!
//! Stress outside the Mises–Schleicher surface relaxes towards the
//! quasi-static return over t_rel. With h = Δt/t_rel, Φ⁺ₙ the overstress
//! left after the previous step and Φ* the trial overstress of this one,
//!
//! Φₙ₊₁ = Φ⁺ₙ e^{−h} + (Φ* − Φ⁺ₙ)(1 − e^{−h})/h,
//!
//! which is exact for an overstress that grows linearly over the step and
//! stable for any h; the plastic multiplier is then
//! Δλ = (Φ* − Φₙ₊₁)/(3G + 3αKΛ + H), applied as in F22/F23. At t_rel = 0
//! it is the quasi-static return (Φₙ₊₁ = 0).

/// The overstress left after a step, from the previous one `phi_prev`, the
/// trial `phi_trial` (> 0) and h = Δt/t_rel.
#[inline]
pub fn overstress(phi_prev: f64, phi_trial: f64, h: f64) -> f64 {
    if h.is_infinite() {
        return 0.0;
    }
    let e = (-h).exp();
    // (1 − e^{−h})/h, by its series for small h.
    let g = if h < 1e-6 {
        1.0 - 0.5 * h
    } else {
        (1.0 - e) / h
    };
    let phi = phi_prev * e + (phi_trial - phi_prev) * g;
    phi.clamp(0.0, phi_trial)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_overstress_decays_exponentially() {
        // No new trial growth: Φ* = Φ⁺ each step.
        let (mut phi, h) = (1.0, 0.1);
        for _ in 0..10 {
            phi = overstress(phi, phi, h);
        }
        assert!((phi - (-1.0f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn quasi_static_limit_returns_to_the_surface() {
        assert_eq!(overstress(0.0, 5.0, f64::INFINITY), 0.0);
    }
}
