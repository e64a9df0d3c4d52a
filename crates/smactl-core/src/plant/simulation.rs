//! The plant itself: state, one integration step (heat, phase, mechanics, resistance) and
//! the noisy measurements, snapshots.

use super::*;
use crate::thermal::{Drive, InputKind};
use crate::Error;
use serde::{Deserialize, Serialize};

/// One sample of the plant: the measurements and, beside them, the truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlantSample {
    /// Plant time, s.
    pub t: f64,
    /// Measured strain (noise and quantisation), fraction.
    pub strain: f64,
    /// True strain `(L - L_0) / L_0`, fraction.
    pub strain_true: f64,
    /// True wire temperature, C.
    pub temperature_true_c: f64,
    /// Measured current, A (for a PWM drive its average over the period, `D Vs / R`).
    pub current_a: f64,
    /// Current that actually flowed (after the non-finite and range guards), A; for a PWM
    /// drive its average over the period.
    pub current_true_a: f64,
    /// Measured voltage across the wire, V (for a PWM drive its average, `D Vs`), so that the
    /// ratio of the two is the resistance for every drive.
    pub voltage_v: f64,
    /// True resistance, ohm.
    pub resistance_true_ohm: f64,
    /// Martensite fraction xi in [0, 1].
    pub xi: f64,
    /// Wire stress, Pa.
    pub stress_pa: f64,
    /// Convection multiplier in effect (mean times fluctuation).
    pub cooling_factor: f64,
    /// The inputs of this step were not usable as given: a non-finite current (taken as 0 A),
    /// a current beyond `max_current_a` (clamped), or a negative, non-finite or too long `dt`.
    pub input_fault: bool,
}

/// The simulated wire: state, disturbances and noise generators. `Clone`, serialisable
/// ([`Plant::snapshot`] / [`Plant::from_snapshot`] round-trip bit for bit), deterministic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plant {
    format: u32,
    params: PlantParams,
    t: f64,
    temperature_c: f64,
    hysteresis: Hysteresis,
    spring_force_n: f64,
    cooling_mean: f64,
    cooling_fluctuation_rms: f64,
    cooling_x: f64,
    /// The last input, in the drive's unit (a current for the current drive).
    current_a: f64,
    /// The driver of the last step (missing in snapshots before drives: a current source).
    #[serde(default, skip_serializing_if = "Drive::is_current")]
    drive: Drive,
    /// The grains family's phase state (absent in the Preisach family, whose `hysteresis` is
    /// the phase; a grains wire's `hysteresis` stays at its martensite start, unused).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    grains: Option<Box<Grains>>,
    rng_measure: Rng,
    rng_disturb: Rng,
    events: Vec<Event>,
    next_event: usize,
}

/// Stress and its partial derivatives for one (austenite fraction, temperature).
#[derive(Clone, Copy, Debug)]
pub(super) struct Stress {
    pub(super) sigma: f64,
    pub(super) d_df: f64,
    pub(super) d_dt: f64,
}

impl Plant {
    /// A plant at ambient temperature, martensitic, with no disturbance, noise seeded by `seed`.
    pub fn new(params: PlantParams, seed: u64) -> Result<Self, Error> {
        params.validate()?;
        let w = Windows::of(&params);
        let t0 = params.ambient_c;
        let mut plant = Self {
            format: SNAPSHOT_FORMAT,
            params,
            t: 0.0,
            temperature_c: t0,
            hysteresis: Hysteresis::new(&w, 0.0),
            spring_force_n: params.spring_force_n,
            cooling_mean: 1.0,
            cooling_fluctuation_rms: 0.0,
            cooling_x: 0.0,
            current_a: 0.0,
            drive: Drive::CURRENT,
            grains: None,
            rng_measure: Rng::new(seed),
            rng_disturb: Rng::new(seed ^ 0xD1B5_4A32_D192_ED03),
            events: Vec::new(),
            next_event: 0,
        };
        if params.family() == Family::Grains {
            // Martensite, then every grain already heated past its start at the ambient (and
            // the spring's stress on the martensite wire) transformed without its rate limit.
            let mut g = Box::new(Grains::new(&params));
            let sigma = plant.stress_of(1.0, g.transformation_strain(), t0).sigma;
            g.advance(&params, t0, sigma, f64::INFINITY);
            plant.grains = Some(g);
            return Ok(plant);
        }
        // Start on the major heating branch: martensite unless the ambient is already inside
        // the heating window, then the self-consistent fraction (no latent heat: the wire
        // was always there).
        let u_m = plant.effective_temperature(0.0, t0);
        plant.hysteresis = Hysteresis::new(&w, u_m);
        if plant.hysteresis.austenite() > 0.0 {
            let u_l = plant.effective_temperature(1.0, t0);
            let (u, point) = plant.solve(t0, 0.0, u_l, u_m, 0.0);
            plant.hysteresis.commit(u, point);
        }
        Ok(plant)
    }

    /// A plant with the preset named `name` (see [`PRESETS`]).
    pub fn preset(name: &str, seed: u64) -> Result<Self, Error> {
        Self::new(PlantParams::preset(name)?, seed)
    }

    /// The parameters.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Plant time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// True wire temperature, C.
    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    /// Martensite fraction xi.
    pub fn xi(&self) -> f64 {
        match &self.grains {
            Some(g) => 1.0 - g.austenite(),
            None => self.hysteresis.martensite(),
        }
    }

    /// The phase hysteresis state (the Preisach family's; unused in the grains family).
    pub fn hysteresis(&self) -> &Hysteresis {
        &self.hysteresis
    }

    /// The grains (the grains family only).
    pub fn grains(&self) -> Option<&Grains> {
        self.grains.as_deref()
    }

    /// The family of this plant's parameters.
    pub fn family(&self) -> Family {
        self.params.family()
    }

    /// Austenite fraction and transformation strain of the family's phase state.
    #[inline]
    fn phase(&self) -> (f64, f64) {
        match &self.grains {
            Some(g) => (g.austenite(), g.transformation_strain()),
            None => {
                let f = self.hysteresis.austenite();
                (f, self.params.eps_l * (1.0 - f))
            }
        }
    }

    /// Spring pre-tension in effect (after load disturbances), N.
    pub fn spring_force_n(&self) -> f64 {
        self.spring_force_n
    }

    /// Convection multiplier in effect.
    pub fn cooling_factor(&self) -> f64 {
        self.cooling_mean * (1.0 + self.cooling_x).max(0.05)
    }

    /// The scheduled events (applied or not), in time order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// True strain now, fraction.
    pub fn strain_true(&self) -> f64 {
        let (f, eps_tr) = self.phase();
        let temp = self.temperature_c;
        let xi = 1.0 - f;
        self.strain_of(xi, eps_tr, temp, self.stress_of(xi, eps_tr, temp).sigma)
    }

    /// Schedules `disturbance` at plant time `t` (a time already past applies at the next
    /// step). Allocates only here, never per step.
    pub fn schedule(&mut self, t: f64, disturbance: Disturbance) -> Result<(), Error> {
        if !t.is_finite() {
            return Err(Error::InvalidInput(format!(
                "event time must be finite, got {t}"
            )));
        }
        disturbance.validate()?;
        let pos = self.events[self.next_event..]
            .iter()
            .position(|e| e.t > t)
            .map_or(self.events.len(), |i| i + self.next_event);
        self.events.insert(pos, Event { t, disturbance });
        Ok(())
    }

    /// Applies `disturbance` now (between steps).
    pub fn apply(&mut self, disturbance: Disturbance) -> Result<(), Error> {
        disturbance.validate()?;
        self.apply_unchecked(disturbance);
        Ok(())
    }

    fn apply_unchecked(&mut self, d: Disturbance) {
        match d {
            Disturbance::Cooling {
                factor,
                fluctuation_rms,
            } => {
                self.cooling_mean = factor;
                self.cooling_fluctuation_rms = fluctuation_rms;
                if fluctuation_rms == 0.0 {
                    self.cooling_x = 0.0;
                }
            }
            Disturbance::Load { delta_n } => {
                self.spring_force_n = (self.spring_force_n + delta_n).max(0.0);
            }
        }
    }

    fn apply_due(&mut self, t: f64) {
        while let Some(e) = self.events.get(self.next_event).copied() {
            if e.t > t {
                break;
            }
            self.apply_unchecked(e.disturbance);
            self.next_event += 1;
        }
    }

    /// Wire stress from the force balance of wire and spring,
    /// `sigma A_0 = F_0 - k L_0 eps(sigma)`, solved for sigma (linear), never negative (a slack
    /// wire carries nothing).
    #[inline]
    pub(super) fn stress(&self, f: f64, temp: f64) -> Stress {
        let xi = 1.0 - f;
        self.stress_of(xi, self.params.eps_l * xi, temp)
    }

    /// [`Self::stress`] for martensite fraction `xi` and transformation strain `eps_tr` (the
    /// Preisach family's `eps_L xi`, the grains family's sum over its grains); the derivative
    /// in the fraction is the Preisach family's (`eps_tr = eps_L xi`).
    #[inline]
    fn stress_of(&self, xi: f64, eps_tr: f64, temp: f64) -> Stress {
        let p = &self.params;
        let kl = p.spring_k_n_per_m * p.length_m;
        let e = p.e_austenite_pa + xi * (p.e_martensite_pa - p.e_austenite_pa);
        let alpha =
            p.alpha_austenite_per_k + xi * (p.alpha_martensite_per_k - p.alpha_austenite_per_k);
        let dtemp = temp - p.reference_c;
        let num = self.spring_force_n - kl * (eps_tr + alpha * dtemp);
        let den = p.cross_section_m2() + kl / e;
        let sigma = num / den;
        if sigma <= 0.0 {
            return Stress {
                sigma: 0.0,
                d_df: 0.0,
                d_dt: 0.0,
            };
        }
        let dnum_dxi =
            -kl * (p.eps_l + (p.alpha_martensite_per_k - p.alpha_austenite_per_k) * dtemp);
        let dden_dxi = -kl * (p.e_martensite_pa - p.e_austenite_pa) / (e * e);
        let dsig_dxi = (dnum_dxi * den - num * dden_dxi) / (den * den);
        Stress {
            sigma,
            d_df: -dsig_dxi,
            d_dt: -kl * alpha / den,
        }
    }

    /// Strain at martensite fraction `xi`, transformation strain `eps_tr`, temperature and
    /// stress.
    #[inline]
    fn strain_of(&self, xi: f64, eps_tr: f64, temp: f64, sigma: f64) -> f64 {
        let p = &self.params;
        let e = p.e_austenite_pa + xi * (p.e_martensite_pa - p.e_austenite_pa);
        let alpha =
            p.alpha_austenite_per_k + xi * (p.alpha_martensite_per_k - p.alpha_austenite_per_k);
        sigma / e + eps_tr + alpha * (temp - p.reference_c)
    }

    #[inline]
    pub(super) fn effective_temperature(&self, f: f64, temp: f64) -> f64 {
        temp - (self.stress(f, temp).sigma - self.params.sigma_ref_pa)
            / self.params.cc_slope_pa_per_k
    }

    #[inline]
    fn resistance(&self, f: f64, temp: f64, strain: f64) -> f64 {
        let p = &self.params;
        let xi = 1.0 - f;
        let rho = (xi * p.rho_martensite_ohm_m + f * p.rho_austenite_ohm_m)
            * (1.0 + p.rho_temp_coeff_per_k * (temp - p.reference_c));
        let stretch = 1.0 + strain;
        rho * p.length_m * stretch * stretch / p.cross_section_m2()
    }

    /// Electrical power of input `u` of `drive` into resistance `r`, W: the drive's power law
    /// with the wire's own resistance; a drive other than a current source is limited to
    /// `max_current_a` (a supply's current limit).
    #[inline]
    fn joule(&self, drive: Drive, u: f64, r: f64) -> f64 {
        match drive.kind {
            InputKind::Current => u * u * r,
            InputKind::Pwm if drive.supply_v / r > self.params.max_current_a => {
                let i = self.params.max_current_a;
                u * i * i * r
            }
            InputKind::Pwm => drive.power(u, r),
            _ => {
                let i = self.params.max_current_a;
                drive.power(u, r).min(i * i * r)
            }
        }
    }

    /// Net heat flow into the wire (Joule heating minus convection and radiation), W.
    #[inline]
    fn heat_flow(&self, drive: Drive, u: f64) -> f64 {
        let p = &self.params;
        let temp = self.temperature_c;
        let (f, eps_tr) = self.phase();
        let xi = 1.0 - f;
        let sigma = self.stress_of(xi, eps_tr, temp).sigma;
        let joule = self.joule(
            drive,
            u,
            self.resistance(f, temp, self.strain_of(xi, eps_tr, temp, sigma)),
        );
        let dt = temp - p.ambient_c;
        let a = p.surface_m2();
        let convection = match self.grains {
            None => {
                self.cooling_factor()
                    * p.h_ref_w_per_m2_k
                    * a
                    * dt
                    * (dt.abs() / p.h_dt_ref_k).powf(p.h_exponent)
            }
            Some(_) => self.cooling_factor() * grains::natural_convection(p, temp) * a * dt,
        };
        let tk = temp + KELVIN;
        let ta = p.ambient_c + KELVIN;
        let radiation =
            p.emissivity * STEFAN_BOLTZMANN * a * (tk * tk * tk * tk - ta * ta * ta * ta);
        joule - convection - radiation
    }

    /// Residual of the substep's coupled equation at effective temperature `u` on the current
    /// branch, and its derivative: `G(u) = u - T(u) + (sigma(f(u), T(u)) - sigma_ref) / C` with
    /// `T(u) = t_free - (H / c_p) (f(u) - f0)`. G is strictly increasing in u.
    #[inline]
    fn residual(&self, u: f64, t_free: f64, f0: f64, hc: f64) -> (f64, f64, BranchPoint, f64) {
        let p = &self.params;
        let w = Windows::of(p);
        let b = self.hysteresis.branch(&w, u);
        let temp = t_free - hc * (b.austenite - f0);
        let s = self.stress(b.austenite, temp);
        let g = u - temp + (s.sigma - p.sigma_ref_pa) / p.cc_slope_pa_per_k;
        let dtemp = -hc * b.slope;
        let dg = 1.0 - dtemp + (s.d_df * b.slope + s.d_dt * dtemp) / p.cc_slope_pa_per_k;
        (g, dg, b, temp)
    }

    /// Root of [`Self::residual`] between `u0` and `u1` (either order) by safeguarded Newton:
    /// a Newton step when it stays inside the bracket, bisection otherwise.
    fn solve(&self, t_free: f64, f0: f64, u0: f64, u1: f64, hc: f64) -> (f64, BranchPoint) {
        let (mut lo, mut hi) = if u0 <= u1 { (u0, u1) } else { (u1, u0) };
        let (g_lo, _, b_lo, _) = self.residual(lo, t_free, f0, hc);
        if g_lo >= 0.0 {
            return (lo, b_lo);
        }
        let (g_hi, _, b_hi, _) = self.residual(hi, t_free, f0, hc);
        if g_hi <= 0.0 {
            return (hi, b_hi);
        }
        let mut u = 0.5 * (lo + hi);
        for _ in 0..100 {
            let (g, dg, _, _) = self.residual(u, t_free, f0, hc);
            if g == 0.0 {
                break;
            }
            if g > 0.0 {
                hi = u;
            } else {
                lo = u;
            }
            let newton = u - g / dg;
            let next = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            let done = (next - u).abs() <= 1e-12 || hi - lo <= 1e-12;
            u = next;
            if done {
                break;
            }
        }
        (u, self.residual(u, t_free, f0, hc).2)
    }

    /// One substep of length `h` at input `u` of `drive`: explicit heat flows, then the phase,
    /// spring and latent heat solved together on the branch the motion selects.
    fn substep(&mut self, drive: Drive, u: f64, h: f64) {
        let p = self.params;
        let hc = p.latent_heat_j_per_kg / p.cp_j_per_kg_k;
        // Temperature if the phase did not move.
        let t_free = (self.temperature_c
            + h * self.heat_flow(drive, u) / p.heat_capacity_j_per_k())
        .clamp(TEMPERATURE_RANGE_C.0, TEMPERATURE_RANGE_C.1);
        if self.grains.is_some() {
            self.substep_grains(t_free, hc, h);
            return;
        }
        let w = Windows::of(&p);
        let f0 = self.hysteresis.austenite();
        let u0 = self.hysteresis.input();
        // The effective temperature the free temperature implies.
        let u_free = self.effective_temperature(f0, t_free);
        self.hysteresis.orient(&w, u_free);
        let free = self.hysteresis.branch(&w, u_free);
        if free.austenite == f0 {
            // Saturated or inside the dead band: nothing transforms.
            self.hysteresis.commit(u_free, free);
            self.temperature_c = t_free;
            return;
        }
        let (u, point) = self.solve(t_free, f0, u0, u_free, hc);
        self.temperature_c = (t_free - hc * (point.austenite - f0))
            .clamp(TEMPERATURE_RANGE_C.0, TEMPERATURE_RANGE_C.1);
        self.hysteresis.commit(u, point);
    }

    /// The grains family's substep: every grain moves at the free temperature and the
    /// spring's stress there (explicitly, within its rate limit), then the latent heat of what
    /// transformed is taken from the temperature. The rate limit bounds what one substep can
    /// transform (`r h`, 0.25 % of a grain per ms by default): 1 ms substeps stay within
    /// 0.023 K of 0.1 ms ones (docs/plant.md).
    fn substep_grains(&mut self, t_free: f64, hc: f64, h: f64) {
        let p = self.params;
        let (f0, eps0) = self.phase();
        let sigma = self.stress_of(1.0 - f0, eps0, t_free).sigma;
        if let Some(g) = self.grains.as_mut() {
            g.advance(&p, t_free, sigma, h);
            self.temperature_c = (t_free - hc * (g.austenite() - f0))
                .clamp(TEMPERATURE_RANGE_C.0, TEMPERATURE_RANGE_C.1);
        }
    }

    /// Advances the plant by `dt` seconds at constant current `current_a` (substeps of at most
    /// `max_substep_s`, disturbances applied at their substep) and returns the sample at the
    /// end. Never panics and never allocates: a non-finite current counts as 0 A, a current
    /// beyond `max_current_a` is clamped, a negative or non-finite `dt` counts as 0 and one
    /// beyond [`MAX_STEP_S`] is clamped; each sets `input_fault`. `dt = 0` only measures.
    pub fn step(&mut self, current_a: f64, dt: f64) -> PlantSample {
        self.step_drive(Drive::CURRENT, current_a, dt)
    }

    /// Advances the plant by `dt` seconds at constant input `u` of `drive` (a current, a
    /// voltage, a PWM duty of the drive's supply averaged over the step, or a power), the wire's
    /// own phase- and temperature-dependent resistance in the power law (`V^2 / R`,
    /// `D Vs^2 / R`). Guards as [`Self::step`]: a non-finite input counts as 0; a current beyond
    /// `max_current_a` is clamped, a duty outside [0, 1] or a negative power is clamped into
    /// range; each sets `input_fault`. Other drives are limited to `max_current_a` (the
    /// supply's current limit) silently.
    pub fn step_drive(&mut self, drive: Drive, u: f64, dt: f64) -> PlantSample {
        let mut fault = false;
        let mut current = if u.is_finite() {
            u
        } else {
            fault = true;
            0.0
        };
        let (lo, hi) = match drive.kind {
            InputKind::Current => (-self.params.max_current_a, self.params.max_current_a),
            InputKind::Voltage => (f64::NEG_INFINITY, f64::INFINITY),
            InputKind::Pwm => (0.0, 1.0),
            InputKind::Power => (0.0, f64::INFINITY),
        };
        if current < lo || current > hi {
            fault = true;
            current = current.clamp(lo, hi);
        }
        let dt = if dt.is_finite() && dt >= 0.0 {
            if dt > MAX_STEP_S {
                fault = true;
                MAX_STEP_S
            } else {
                dt
            }
        } else {
            fault = true;
            0.0
        };
        self.current_a = current;
        self.drive = drive;
        if dt > 0.0 {
            self.fluctuate(dt);
            let n = (dt / self.params.max_substep_s).ceil().max(1.0) as usize;
            let h = dt / n as f64;
            let t0 = self.t;
            for k in 0..n {
                self.apply_due(t0 + k as f64 * h);
                self.substep(drive, current, h);
            }
            self.t = t0 + dt;
        }
        self.measure(fault)
    }

    /// Runs one step per entry of `currents`, each `dt` long, and returns every sample.
    pub fn run(&mut self, currents: &[f64], dt: f64) -> Vec<PlantSample> {
        let mut out = Vec::with_capacity(currents.len());
        for &i in currents {
            out.push(self.step(i, dt));
        }
        out
    }

    /// Advances the cooling-rate fluctuation (exact Ornstein-Uhlenbeck update over `dt`).
    fn fluctuate(&mut self, dt: f64) {
        if self.cooling_fluctuation_rms > 0.0 {
            let a = (-dt / self.params.air_fluctuation_tau_s).exp();
            let z = self.rng_disturb.normal();
            self.cooling_x =
                a * self.cooling_x + self.cooling_fluctuation_rms * (1.0 - a * a).sqrt() * z;
        }
    }

    fn measure(&mut self, input_fault: bool) -> PlantSample {
        let p = self.params;
        let (f, eps_tr) = self.phase();
        let temp = self.temperature_c;
        let sigma = self.stress_of(1.0 - f, eps_tr, temp).sigma;
        let strain_true = self.strain_of(1.0 - f, eps_tr, temp, sigma);
        let r = self.resistance(f, temp, strain_true);
        let quantise = |x: f64, q: f64| if q > 0.0 { (x / q).round() * q } else { x };
        let strain = quantise(
            strain_true + p.strain_noise_rms * self.rng_measure.normal(),
            p.strain_quantum,
        );
        let (i_true, v_true) = self.current_voltage(r);
        let current_meas = quantise(
            i_true + p.current_noise_rms_a * self.rng_measure.normal(),
            p.current_quantum_a,
        );
        let voltage = quantise(
            v_true + p.voltage_noise_rms_v * self.rng_measure.normal(),
            p.voltage_quantum_v,
        );
        PlantSample {
            t: self.t,
            strain,
            strain_true,
            temperature_true_c: temp,
            current_a: current_meas,
            current_true_a: i_true,
            voltage_v: voltage,
            resistance_true_ohm: r,
            xi: 1.0 - f,
            stress_pa: sigma,
            cooling_factor: self.cooling_factor(),
            input_fault,
        }
    }

    /// The true current and voltage of the last input through resistance `r`: the current and
    /// `I R` for a current source; for a PWM drive both averaged over the period (`D Vs / R`,
    /// `D Vs`), so their ratio is the resistance; a power or voltage drive as the power it
    /// delivers (after the supply's current limit).
    fn current_voltage(&self, r: f64) -> (f64, f64) {
        let u = self.current_a;
        match self.drive.kind {
            InputKind::Current => (u, u * r),
            InputKind::Pwm => {
                let i_on = (self.drive.supply_v / r).min(self.params.max_current_a);
                (u * i_on, u * i_on * r)
            }
            _ => {
                let i = (self.joule(self.drive, u, r) / r).sqrt();
                (i, i * r)
            }
        }
    }

    /// The whole state as JSON (floats round-trip exactly).
    pub fn snapshot(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Restores a state written by [`Plant::snapshot`]; unknown or missing keys, another
    /// format version or out-of-range values are errors.
    pub fn from_snapshot(text: &str) -> Result<Self, Error> {
        let mut plant: Self = crate::error::from_json_named("plant snapshot", text, Error::Model)?;
        if plant.format != SNAPSHOT_FORMAT {
            return Err(Error::Model(format!(
                "plant snapshot: format {} is not the supported {SNAPSHOT_FORMAT}",
                plant.format
            )));
        }
        plant.params.validate()?;
        plant.hysteresis.validate()?;
        match (plant.params.family(), plant.grains.as_mut()) {
            (Family::Grains, Some(g)) => g.restore(&plant.params)?,
            (Family::Preisach, None) => {}
            (family, _) => {
                return Err(Error::Model(format!(
                    "plant snapshot: the parameters are of the {} family but the phase state is                      not",
                    family.name()
                )))
            }
        }
        plant
            .drive
            .validate()
            .map_err(|m| Error::Model(format!("plant snapshot: {m}")))?;
        let finite = [
            plant.t,
            plant.temperature_c,
            plant.spring_force_n,
            plant.cooling_mean,
            plant.cooling_fluctuation_rms,
            plant.cooling_x,
            plant.current_a,
        ];
        if finite.iter().any(|v| !v.is_finite()) || plant.next_event > plant.events.len() {
            return Err(Error::Model(
                "plant snapshot: non-finite state or bad event cursor".into(),
            ));
        }
        for e in &plant.events {
            e.disturbance
                .validate()
                .map_err(|m| Error::Model(format!("plant snapshot: event: {m}")))?;
        }
        Ok(plant)
    }
}
