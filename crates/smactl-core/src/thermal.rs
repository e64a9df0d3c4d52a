//! Wire temperature from current: the lumped model (2.18) with the convection law (2.19),
//! discretised by forward Euler as (2.38).
//!
//! `m c_p dT/dt = u^2 R - h(T) A l (T - T_a)`, `h(T) = h0 + h2 T^2`, `A = pi d`.
//! The thesis gives h2 with T in Celsius (its ambient is 21 C), so temperatures here are Celsius.
//! (2.38) prints the loss as `h A (T - T_a)`; (2.18) and the SPEC have `h A l`, used in both.

use serde::{Deserialize, Serialize};

/// Largest latent-heat gain `g` of [`ThermalParams::latent_factor`]: the wire keeps at least
/// 1/51 of a heat-only step (a full transformation over 0.6 K would need g = 50).
pub const LATENT_GAIN_MAX: f64 = 50.0;

/// Thermal parameters of one wire. Defaults are Table 2.1 of the thesis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThermalParams {
    /// Mass m, grams.
    pub mass_g: f64,
    /// Specific heat capacity c_p, J/(g K).
    pub cp_j_per_g_k: f64,
    /// Length l, metres.
    pub length_m: f64,
    /// Diameter d, metres.
    pub diameter_m: f64,
    /// Ambient temperature T_a, Celsius.
    pub ambient_c: f64,
    /// Convection coefficient h0, W/(m^2 K).
    pub h0: f64,
    /// Convection coefficient h2, W/(m^2 K^3).
    pub h2: f64,
    /// Resistance used when no V/I measurement is available, ohms. 2.0 ohm is Dynalloy's
    /// 0.5 ohm/inch (about 20 ohm/m) for 0.010" Flexinol, times 0.1 m.
    pub resistance_ohm: f64,
    /// Latent heat of the martensite-austenite transformation, J/g: absorbed on heating,
    /// released on cooling, in proportion to the fraction transformed, which the controller
    /// reads off its model's strain ([`Self::latent_factor`]). Table 2.1 and (2.38) have none
    /// (0); Dynalloy gives 5.78 cal/g = 24.18 J/g for Flexinol. Without it the estimate runs
    /// ahead of the wire through every transformation and ends up to H/c_p = 29 K times the
    /// fraction transformed off. Missing in JSON: 0 (model files before the field).
    #[serde(default)]
    pub latent_heat_j_per_g: f64,
}

impl Default for ThermalParams {
    fn default() -> Self {
        Self::thesis()
    }
}

impl ThermalParams {
    /// Table 2.1: the thesis's 0.254 mm x 10 cm Flexinol wire.
    pub const fn thesis() -> Self {
        Self {
            mass_g: 0.03166,
            cp_j_per_g_k: 0.8368,
            length_m: 0.1,
            diameter_m: 0.254e-3,
            ambient_c: 21.0,
            h0: 55.0,
            h2: 6e-5,
            resistance_ohm: 2.0,
            latent_heat_j_per_g: 0.0,
        }
    }

    /// The same wire with its convection (`h0` and `h2`) multiplied by `k`.
    #[inline]
    pub fn with_convection_scale(&self, k: f64) -> Self {
        Self {
            h0: self.h0 * k,
            h2: self.h2 * k,
            ..*self
        }
    }

    /// Heat capacity m c_p, J/K.
    #[inline]
    pub fn heat_capacity(&self) -> f64 {
        self.mass_g * self.cp_j_per_g_k
    }

    /// Convective area per unit h, `A l = pi d l`, m^2.
    #[inline]
    pub fn surface_m2(&self) -> f64 {
        core::f64::consts::PI * self.diameter_m * self.length_m
    }

    /// dT/dt of (2.18) at temperature `t` (C), current `u` (A), resistance `r` (ohm).
    #[inline]
    pub fn derivative(&self, t: f64, u: f64, r: f64) -> f64 {
        let h = self.h0 + self.h2 * t * t;
        (u * u * r - h * self.surface_m2() * (t - self.ambient_c)) / self.heat_capacity()
    }

    /// One step of (2.38): `T(k+1) = T(k) + Ts dT/dt`.
    #[inline]
    pub fn step(&self, t: f64, u: f64, r: f64, ts: f64) -> f64 {
        t + ts * self.derivative(t, u, r)
    }

    /// One step of (2.38) with its partial derivatives `(T(k+1), dT(k+1)/dT(k), dT(k+1)/du(k))`,
    /// as the MPC's Jacobian needs them.
    #[inline]
    pub fn step_partials(&self, t: f64, u: f64, r: f64, ts: f64) -> (f64, f64, f64) {
        let a = self.surface_m2();
        let c = self.heat_capacity();
        let h = self.h0 + self.h2 * t * t;
        let dh_dt = 2.0 * self.h2 * t;
        let next = t + ts * (u * u * r - h * a * (t - self.ambient_c)) / c;
        let d_dt = 1.0 - ts * a * (h + dh_dt * (t - self.ambient_c)) / c;
        let d_du = ts * 2.0 * u * r / c;
        (next, d_dt, d_du)
    }

    /// The share `1 / (1 + g)` of a heat-only temperature step `dt_free` that the wire keeps
    /// when its strain moves by `dy` over the step (the model's secant): the fraction
    /// `-dy / span` transforms, absorbing (heating) or releasing (cooling) `H` per unit, so
    /// `g = (H / c_p) (-dy / span) / dt_free`. `span` is the strain from the cold to the hot end
    /// of the major loop (`y_cold - y_hot`). 1 without latent heat, without a move, or when
    /// the model moves against the wire (g < 0 is a fitting artefact); `g` is capped at
    /// [`LATENT_GAIN_MAX`] so a non-finite or absurd input never stalls the estimate.
    #[inline]
    pub fn latent_factor(&self, dt_free: f64, dy: f64, span: f64) -> f64 {
        if self.latent_heat_j_per_g <= 0.0 || dt_free == 0.0 || span == 0.0 {
            return 1.0;
        }
        let g = self.latent_heat_j_per_g / self.cp_j_per_g_k * (-dy / span) / dt_free;
        if g.is_finite() && g > 0.0 {
            1.0 / (1.0 + g.min(LATENT_GAIN_MAX))
        } else {
            1.0
        }
    }

    /// Temperature at which heating `u^2 r` balances convection (the fixed point of (2.18)),
    /// by Newton's method from above; used for feedforward and for identification's levels.
    pub fn steady_state(&self, u: f64, r: f64) -> f64 {
        let a = self.surface_m2();
        let p = u * u * r;
        // Start where the linear model (h = h0) would settle; the h2 term only lowers it.
        let mut t = self.ambient_c + p / (self.h0 * a);
        for _ in 0..50 {
            let h = self.h0 + self.h2 * t * t;
            let f = p - h * a * (t - self.ambient_c);
            let df = -a * (h + 2.0 * self.h2 * t * (t - self.ambient_c));
            let next = t - f / df;
            if !next.is_finite() || (next - t).abs() < 1e-12 {
                break;
            }
            t = next;
        }
        t
    }

    /// Inverse of [`Self::steady_state`]: the current that holds the wire at `t` (C), or 0 below
    /// ambient.
    pub fn steady_current(&self, t: f64, r: f64) -> f64 {
        let h = self.h0 + self.h2 * t * t;
        let p = h * self.surface_m2() * (t - self.ambient_c);
        if p <= 0.0 || r <= 0.0 {
            0.0
        } else {
            (p / r).sqrt()
        }
    }

    /// Checks that every parameter is finite and physical; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("mass_g", self.mass_g),
            ("cp_j_per_g_k", self.cp_j_per_g_k),
            ("length_m", self.length_m),
            ("diameter_m", self.diameter_m),
            ("h0", self.h0),
            ("resistance_ohm", self.resistance_ohm),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("thermal.{name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.latent_heat_j_per_g.is_finite() && self.latent_heat_j_per_g >= 0.0) {
            return Err(format!(
                "thermal.latent_heat_j_per_g must be finite and >= 0, got {}",
                self.latent_heat_j_per_g
            ));
        }
        if !(self.h2.is_finite() && self.h2 >= 0.0) {
            return Err(format!(
                "thermal.h2 must be finite and >= 0, got {}",
                self.h2
            ));
        }
        if !self.ambient_c.is_finite() {
            return Err(format!(
                "thermal.ambient_c must be finite, got {}",
                self.ambient_c
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn thesis_wire_time_constant_is_about_six_seconds() {
        let p = ThermalParams::thesis();
        let tau = p.heat_capacity() / (p.h0 * p.surface_m2());
        assert!((5.5..6.5).contains(&tau), "tau = {tau}");
    }

    #[test]
    fn steady_state_is_a_fixed_point_and_inverts() {
        let p = ThermalParams::thesis();
        for u in [0.15, 0.3, 0.5] {
            let t = p.steady_state(u, p.resistance_ohm);
            assert!(p.derivative(t, u, p.resistance_ohm).abs() < 1e-9);
            assert!((p.steady_current(t, p.resistance_ohm) - u).abs() < 1e-9);
        }
        // 150 mA to 500 mA spans roughly 31 C to 130 C on the thesis wire.
        let lo = p.steady_state(0.15, 2.0);
        let hi = p.steady_state(0.5, 2.0);
        assert!(
            (28.0..35.0).contains(&lo) && (110.0..140.0).contains(&hi),
            "{lo} {hi}"
        );
    }

    #[test]
    fn latent_heat_slows_a_transforming_step_both_ways() {
        let p = ThermalParams {
            latent_heat_j_per_g: 24.18,
            ..ThermalParams::thesis()
        };
        let k = 24.18 / 0.8368; // H / c_p, K
                                // Heating 1 K while the strain falls by 1 % of a 4 % span: a quarter transforms.
        let f = p.latent_factor(1.0, -0.0004, 0.04);
        assert!((f - 1.0 / (1.0 + k * 0.01)).abs() < 1e-12, "{f}");
        // Cooling the same way round releases the same heat: the same share.
        assert_eq!(p.latent_factor(-1.0, 0.0004, 0.04), f);
        // No latent heat, no move, a wrong-way model or nonsense: the heat-only step.
        assert_eq!(
            ThermalParams::thesis().latent_factor(1.0, -0.0004, 0.04),
            1.0
        );
        for (dt, dy, span) in [
            (0.0, -1.0, 0.04),
            (1.0, 0.0, 0.04),
            (1.0, 0.0004, 0.04),
            (1.0, f64::NAN, 0.04),
            (1.0, -0.0004, 0.0),
        ] {
            assert_eq!(p.latent_factor(dt, dy, span), 1.0, "{dt} {dy} {span}");
        }
        assert_eq!(
            p.latent_factor(1e-12, -1.0, 0.04),
            1.0 / (1.0 + LATENT_GAIN_MAX)
        );
        assert!(ThermalParams {
            latent_heat_j_per_g: -1.0,
            ..p
        }
        .validate()
        .unwrap_err()
        .contains("latent_heat_j_per_g"));
    }

    proptest! {
        #[test]
        fn partials_match_finite_differences(t in 0.0f64..150.0, u in 0.0f64..0.6) {
            let p = ThermalParams::thesis();
            let (next, d_dt, d_du) = p.step_partials(t, u, 2.0, 0.03);
            prop_assert!((next - p.step(t, u, 2.0, 0.03)).abs() < 1e-12);
            let h = 1e-6;
            let fd_t = (p.step(t + h, u, 2.0, 0.03) - p.step(t - h, u, 2.0, 0.03)) / (2.0 * h);
            let fd_u = (p.step(t, u + h, 2.0, 0.03) - p.step(t, u - h, 2.0, 0.03)) / (2.0 * h);
            prop_assert!((fd_t - d_dt).abs() < 1e-7);
            prop_assert!((fd_u - d_du).abs() < 1e-7);
        }
    }
}
