//! Wire temperature from the electrical input: the lumped model (2.18) with the convection law
//! (2.19), discretised by forward Euler as (2.38).
//!
//! `m c_p dT/dt = P(u, R) - h(T) A l (T - T_a)`, `h(T) = h0 + h2 T^2`, `A = pi d`, where
//! `P(u, R)` is the electrical power the input `u` delivers ([`Drive::power`]): `u^2 R` for a
//! current (the thesis's (2.18)), `u^2 / R` for a voltage, `D Vs^2 / R` for a PWM duty `D` of a
//! supply `Vs` (the duty averaged over the period: the PWM frequency must be far above the
//! control loop's), or `u` itself for a commanded power.
//! The thesis gives h2 with T in Celsius (its ambient is 21 C), so temperatures here are Celsius.
//! (2.38) prints the loss as `h A (T - T_a)`; (2.18) and the SPEC have `h A l`, used in both.

use serde::{Deserialize, Serialize};

/// Highest supply voltage a PWM drive may declare, V: beyond any bench heating a Nitinol wire
/// (and the absolute bound of the config's `supply_v`).
pub const SUPPLY_MAX_V: f64 = 100.0;

/// What the controller's command `u` is: the electrical input of the wire's driver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputKind {
    /// A current source (the thesis's V/I converter): `u` in A, `P = u^2 R`.
    #[default]
    Current,
    /// A voltage across the wire: `u` in V, `P = u^2 / R`.
    Voltage,
    /// A PWM duty cycle (0..1) of a supply voltage `Vs`: `P = u Vs^2 / R`, the duty averaged
    /// over each control period (the PWM frequency far above the loop's).
    Pwm,
    /// An electrical power: `u` in W, `P = u`.
    Power,
}

impl InputKind {
    /// `"current"`, `"voltage"`, `"pwm"` or `"power"`.
    pub fn as_str(self) -> &'static str {
        match self {
            InputKind::Current => "current",
            InputKind::Voltage => "voltage",
            InputKind::Pwm => "pwm",
            InputKind::Power => "power",
        }
    }

    /// Parses `"current"`, `"voltage"`, `"pwm"` or `"power"`; the error lists them.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "current" => Ok(InputKind::Current),
            "voltage" => Ok(InputKind::Voltage),
            "pwm" => Ok(InputKind::Pwm),
            "power" => Ok(InputKind::Power),
            _ => Err(format!(
                "input must be one of current, voltage, pwm, power; got {s:?}"
            )),
        }
    }

    /// The unit of `u`: `"A"`, `"V"`, `"duty"` (a fraction 0..1) or `"W"`.
    pub fn unit(self) -> &'static str {
        match self {
            InputKind::Current => "A",
            InputKind::Voltage => "V",
            InputKind::Pwm => "duty",
            InputKind::Power => "W",
        }
    }
}

/// The wire's driver: the input kind and, for PWM, the supply voltage. Maps the command `u` to
/// the electrical power it delivers into a resistance `r`; everything thermal goes through it.
/// In JSON: `{"kind": "pwm", "supply_v": 24.0, "unit": "duty"}` (`unit` written for the
/// reader, checked when present; `supply_v` only for PWM).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DriveFile", into = "DriveFile")]
pub struct Drive {
    /// What `u` is.
    pub kind: InputKind,
    /// Supply voltage of a PWM drive, V (0 for the other kinds).
    pub supply_v: f64,
}

/// The JSON form of [`Drive`].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DriveFile {
    kind: InputKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    supply_v: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    unit: Option<String>,
}

impl From<Drive> for DriveFile {
    fn from(d: Drive) -> Self {
        Self {
            kind: d.kind,
            supply_v: (d.kind == InputKind::Pwm).then_some(d.supply_v),
            unit: Some(d.kind.unit().into()),
        }
    }
}

impl TryFrom<DriveFile> for Drive {
    type Error = String;
    fn try_from(f: DriveFile) -> Result<Self, String> {
        let d = match (f.kind, f.supply_v) {
            (InputKind::Pwm, Some(v)) => Drive::pwm(v),
            (InputKind::Pwm, None) => return Err("a pwm input needs supply_v (V)".into()),
            (k, None) => Drive {
                kind: k,
                supply_v: 0.0,
            },
            (k, Some(_)) => {
                return Err(format!(
                    "supply_v is for a pwm input only, the kind is {}",
                    k.as_str()
                ))
            }
        };
        if let Some(u) = f.unit {
            if u != d.kind.unit() {
                return Err(format!(
                    "unit of a {} input is {:?}, got {u:?}",
                    d.kind.as_str(),
                    d.kind.unit()
                ));
            }
        }
        d.validate()?;
        Ok(d)
    }
}

impl Drive {
    /// A current source (the default).
    pub const CURRENT: Drive = Drive {
        kind: InputKind::Current,
        supply_v: 0.0,
    };

    /// A PWM duty of a supply of `supply_v` volts.
    pub const fn pwm(supply_v: f64) -> Self {
        Self {
            kind: InputKind::Pwm,
            supply_v,
        }
    }

    /// A drive of kind `kind` (`supply_v` is used for PWM only).
    pub const fn new(kind: InputKind, supply_v: f64) -> Self {
        Self {
            kind,
            supply_v: if matches!(kind, InputKind::Pwm) {
                supply_v
            } else {
                0.0
            },
        }
    }

    /// The drive named `kind` (see [`InputKind::parse`]) with `supply_v` for PWM, validated.
    pub fn parse(kind: &str, supply_v: f64) -> Result<Self, String> {
        let d = Self::new(InputKind::parse(kind)?, supply_v);
        d.validate()?;
        Ok(d)
    }

    /// Whether this is the current input (the model files before input kinds).
    pub fn is_current(&self) -> bool {
        self.kind == InputKind::Current
    }

    /// Electrical power, W, delivered by the command `u` into a resistance `r` (ohm).
    #[inline]
    pub fn power(&self, u: f64, r: f64) -> f64 {
        match self.kind {
            InputKind::Current => u * u * r,
            InputKind::Voltage => u * u / r,
            InputKind::Pwm => u * (self.supply_v * self.supply_v) / r,
            InputKind::Power => u,
        }
    }

    /// dP/du at `u`, `r`.
    #[inline]
    pub fn dpower_du(&self, u: f64, r: f64) -> f64 {
        match self.kind {
            InputKind::Current => 2.0 * u * r,
            InputKind::Voltage => 2.0 * u / r,
            InputKind::Pwm => self.supply_v * self.supply_v / r,
            InputKind::Power => 1.0,
        }
    }

    /// The command that delivers power `p` (W, >= 0) into `r` (the inverse of [`Self::power`]
    /// on u >= 0); 0 for `p <= 0` or `r <= 0` (NaN stays NaN).
    #[inline]
    pub fn input_for_power(&self, p: f64, r: f64) -> f64 {
        if p <= 0.0 || r <= 0.0 {
            return 0.0;
        }
        match self.kind {
            InputKind::Current => (p / r).sqrt(),
            InputKind::Voltage => (p * r).sqrt(),
            InputKind::Pwm => p * r / (self.supply_v * self.supply_v),
            InputKind::Power => p,
        }
    }

    /// The current through `r` that delivers the same power as `u`, A (`u` itself for the
    /// current input); for PWM the RMS current over the period.
    #[inline]
    pub fn equivalent_current(&self, u: f64, r: f64) -> f64 {
        match self.kind {
            InputKind::Current => u,
            _ => (self.power(u, r).max(0.0) / r).sqrt(),
        }
    }

    /// Checks the supply of a PWM drive; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.kind == InputKind::Pwm
            && !(self.supply_v.is_finite() && self.supply_v > 0.0 && self.supply_v <= SUPPLY_MAX_V)
        {
            return Err(format!(
                "input.supply_v must be finite, > 0 and <= {SUPPLY_MAX_V} V, got {}",
                self.supply_v
            ));
        }
        Ok(())
    }
}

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
    /// The driver: what the command `u` is and the power it delivers. Missing in JSON: the
    /// current input (model files before input kinds); not written for the current input, so
    /// those files and snapshots read and write as before.
    #[serde(default, skip_serializing_if = "Drive::is_current")]
    pub input: Drive,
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
            input: Drive::CURRENT,
        }
    }

    /// The same wire driven by `input`.
    #[inline]
    pub fn with_input(&self, input: Drive) -> Self {
        Self { input, ..*self }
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

    /// dT/dt of (2.18) at temperature `t` (C), input `u` (in the drive's unit), resistance `r`
    /// (ohm).
    #[inline]
    pub fn derivative(&self, t: f64, u: f64, r: f64) -> f64 {
        let h = self.h0 + self.h2 * t * t;
        (self.input.power(u, r) - h * self.surface_m2() * (t - self.ambient_c))
            / self.heat_capacity()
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
        let next = t + ts * (self.input.power(u, r) - h * a * (t - self.ambient_c)) / c;
        let d_dt = 1.0 - ts * a * (h + dh_dt * (t - self.ambient_c)) / c;
        let d_du = match self.input.kind {
            // The expression of the current-only model, kept for its bits.
            InputKind::Current => ts * 2.0 * u * r / c,
            _ => ts * self.input.dpower_du(u, r) / c,
        };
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

    /// Temperature at which heating `P(u, r)` balances convection (the fixed point of (2.18)),
    /// by Newton's method from above; used for feedforward and for identification's levels.
    pub fn steady_state(&self, u: f64, r: f64) -> f64 {
        let a = self.surface_m2();
        let p = self.input.power(u, r);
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

    /// Inverse of [`Self::steady_state`]: the input (in the drive's unit; a current for the
    /// current input) that holds the wire at `t` (C), or 0 below ambient.
    pub fn steady_current(&self, t: f64, r: f64) -> f64 {
        let h = self.h0 + self.h2 * t * t;
        let p = h * self.surface_m2() * (t - self.ambient_c);
        self.input.input_for_power(p, r)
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
        self.input.validate().map_err(|m| format!("thermal.{m}"))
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

    fn drives() -> impl Strategy<Value = Drive> {
        prop_oneof![
            Just(Drive::CURRENT),
            Just(Drive::new(InputKind::Voltage, 0.0)),
            (1.0f64..48.0).prop_map(Drive::pwm),
            Just(Drive::new(InputKind::Power, 0.0)),
        ]
    }

    #[test]
    fn drive_json_roundtrips_and_old_files_are_current() {
        let th = ThermalParams::thesis();
        let text = serde_json::to_string(&th).unwrap();
        assert!(!text.contains("input"), "{text}");
        let back: ThermalParams = serde_json::from_str(&text).unwrap();
        assert_eq!(back.input, Drive::CURRENT);
        let pwm = th.with_input(Drive::pwm(24.0));
        let text = serde_json::to_string(&pwm).unwrap();
        assert!(
            text.contains(r#""input":{"kind":"pwm","supply_v":24.0,"unit":"duty"}"#),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<ThermalParams>(&text).unwrap(), pwm);
        // One name for each kind (smactl import's mapping files use the same ones).
        assert!(serde_json::from_str::<Drive>(r#"{"kind": "duty", "supply_v": 24}"#).is_err());
        assert!(Drive::parse("duty", 24.0).is_err());
        let v: Drive = serde_json::from_str(r#"{"kind": "voltage"}"#).unwrap();
        assert_eq!(v, Drive::new(InputKind::Voltage, 0.0));
        for (bad, says) in [
            (r#"{"kind": "pwm"}"#, "supply_v"),
            (r#"{"kind": "pwm", "supply_v": -3}"#, "supply_v"),
            (r#"{"kind": "voltage", "supply_v": 3}"#, "pwm input only"),
            (r#"{"kind": "power", "unit": "A"}"#, "unit"),
            (r#"{"kind": "amps"}"#, "unknown variant"),
        ] {
            let e = serde_json::from_str::<Drive>(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
        assert!(ThermalParams {
            input: Drive::pwm(f64::NAN),
            ..th
        }
        .validate()
        .unwrap_err()
        .contains("thermal.input.supply_v"));
    }

    #[test]
    fn each_kind_delivers_its_power() {
        let r = 3.0;
        assert_eq!(Drive::CURRENT.power(0.5, r), 0.75);
        assert_eq!(Drive::new(InputKind::Voltage, 0.0).power(6.0, r), 12.0);
        assert_eq!(Drive::pwm(24.0).power(0.25, r), 48.0);
        assert_eq!(Drive::new(InputKind::Power, 0.0).power(5.0, r), 5.0);
        // The current input is the thesis's model, bit for bit.
        let th = ThermalParams::thesis();
        let (t, u, ts) = (60.0, 0.3, 0.03);
        let c = th.heat_capacity();
        let h = th.h0 + th.h2 * t * t;
        let old = t + ts * (u * u * 2.0 - h * th.surface_m2() * (t - th.ambient_c)) / c;
        assert_eq!(th.step(t, u, 2.0, ts), old);
        assert_eq!(th.step_partials(t, u, 2.0, ts).2, ts * 2.0 * u * 2.0 / c);
    }

    proptest! {
        #[test]
        fn every_kind_inverts_and_holds_its_steady_state(
            d in drives(), p in 0.01f64..20.0, r in 0.2f64..20.0, t in 30.0f64..200.0,
        ) {
            let u = d.input_for_power(p, r);
            prop_assert!((d.power(u, r) - p).abs() <= 1e-9 * p);
            let q = (d.equivalent_current(u, r).powi(2) * r - p).abs();
            prop_assert!(q <= 1e-9 * p, "{q}");
            let th = ThermalParams::thesis().with_input(d);
            let u = th.steady_current(t, r);
            prop_assert!(th.derivative(t, u, r).abs() < 1e-9 * th.heat_capacity().recip());
            prop_assert!((th.steady_state(u, r) - t).abs() < 1e-7);
        }

        #[test]
        fn every_kind_partials_match_finite_differences(
            d in drives(), t in 0.0f64..150.0, p in 0.0f64..2.0, r in 0.5f64..10.0,
        ) {
            let th = ThermalParams::thesis().with_input(d);
            let u = d.input_for_power(p, r);
            let (next, d_dt, d_du) = th.step_partials(t, u, r, 0.03);
            prop_assert!((next - th.step(t, u, r, 0.03)).abs() < 1e-12 * (1.0 + next.abs()));
            let h = 1e-6 * (1.0 + u);
            let fd_u = (th.step(t, u + h, r, 0.03) - th.step(t, u - h, r, 0.03)) / (2.0 * h);
            prop_assert!((fd_u - d_du).abs() <= 1e-6 * (1.0 + d_du.abs()), "{fd_u} {d_du}");
            let fd_t = (th.step(t + 1e-6, u, r, 0.03) - th.step(t - 1e-6, u, r, 0.03)) / 2e-6;
            prop_assert!((fd_t - d_dt).abs() < 1e-7);
            prop_assert!((d.dpower_du(u, r) * 0.03 / th.heat_capacity() - d_du).abs()
                <= 1e-12 * (1.0 + d_du.abs()));
        }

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
