//! The simulated wire's parameters, their presets and their validation.

use super::*;
use crate::Error;
use serde::{Deserialize, Serialize};

/// Parameters of the simulated wire. Defaults ([`PlantParams::flexinol_90c`]) resemble the
/// thesis's 0.254 mm x 10 cm Flexinol wire (Dynalloy, 90 C "HT" alloy) under a bias spring.
///
/// Sources: "thesis" is Srivastava 2016 (Table 2.1, sections 2.5-2.6); "Dynalloy" is the
/// datasheet *Technical Characteristics of Flexinol Actuator Wires* (F1140 Rev I.2);
/// "Liang-Rogers" is Liang & Rogers, J. Intell. Mater. Syst. Struct. 1 (1990) 207;
/// "Brinson" is Brinson, J. Intell. Mater. Syst. Struct. 4 (1993) 229; "Morgan" is Morgan,
/// Adv. Heat Transfer 11 (1975) 199 (as tabulated in Incropera & DeWitt, Table 9.1).
/// "Assumption" marks a value chosen here, with the reason.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Wire length L_0 at its stress-free austenite shape, m. 0.1 m: thesis, section 2.5.
    pub length_m: f64,
    /// Wire diameter d, m. 0.254 mm (0.010"): thesis, section 2.5.
    pub diameter_m: f64,
    /// Density, kg/m^3. 6450: Dynalloy (6.45 g/cm^3). Gives m = 0.0327 g for the default wire
    /// (the thesis's Table 2.1 has 0.03166 g).
    pub density_kg_m3: f64,
    /// Specific heat c_p, J/(kg K). 836.8: Dynalloy (0.2 cal/(g C)), the same as Table 2.1.
    pub cp_j_per_kg_k: f64,
    /// Latent heat H of the martensite <-> austenite transformation, J/kg. 24180: Dynalloy
    /// (5.78 cal/g). Absorbed on heating (M -> A), released on cooling. The controller's
    /// model uses the same datasheet value, through its own identified strain rather than
    /// this phase fraction (`ThermalParams::latent_heat_j_per_g`).
    pub latent_heat_j_per_kg: f64,
    /// Ambient temperature T_a, C. 21: thesis, Table 2.1.
    pub ambient_c: f64,
    /// Reference temperature of the stress-free length and of the resistivities, C.
    /// 20: assumption (room temperature).
    pub reference_c: f64,
    /// Convection coefficient at `h_dt_ref_k` above ambient with the shielding tube on,
    /// W/(m^2 K). 55: the thesis's h0 (Table 2.1), which is Morgan's free-air value
    /// (about 78 at dT = 80 K for this diameter) reduced by the tube.
    pub h_ref_w_per_m2_k: f64,
    /// Temperature excess at which `h_ref_w_per_m2_k` holds, K. 80: assumption (mid range).
    pub h_dt_ref_k: f64,
    /// Exponent n of `h ~ dT^n`. 0.148: Morgan, `Nu = 1.02 Ra^0.148` for 1e-2 < Ra < 1e2
    /// (Ra is 0.01-0.1 for this wire), with `Ra ~ dT`.
    pub h_exponent: f64,
    /// Emissivity of the wire surface for radiation to the room. 0.3: assumption (thin oxide
    /// on NiTi; radiation is below 6 % of the losses at 130 C).
    pub emissivity: f64,
    /// Austenite start temperature A_s at `sigma_ref_pa`, C. 90: Dynalloy's "90 C HT
    /// austenite start temperature alloy, at 172 MPa".
    pub as_c: f64,
    /// Austenite finish temperature A_f at `sigma_ref_pa`, C. 102: assumption (a 12 K wide
    /// transformation, typical of binary NiTi actuator wire).
    pub af_c: f64,
    /// Martensite start temperature M_s at `sigma_ref_pa`, C. 84: assumption, with `mf_c`
    /// chosen for an 18 K gap between the heating and cooling branches at mid transformation
    /// (15-20 K is typical of Flexinol); must be below `as_c`.
    pub ms_c: f64,
    /// Martensite finish temperature M_f at `sigma_ref_pa`, C. 72: assumption, see `ms_c`.
    pub mf_c: f64,
    /// Stress at which the four transformation temperatures hold, Pa. 172 MPa: Dynalloy.
    pub sigma_ref_pa: f64,
    /// Clausius-Clapeyron slope C (the same for both transformations), Pa/K. 7 MPa/K: typical
    /// for NiTi (5-8 MPa/K; Brinson uses C_M = 8 MPa/K).
    pub cc_slope_pa_per_k: f64,
    /// Young's modulus of austenite E_A, Pa. 75 GPa: Dynalloy (approximate), as in the
    /// NiTi literature (Brinson: 67 GPa). E(xi) is Brinson's rule `E_A + xi (E_M - E_A)`.
    pub e_austenite_pa: f64,
    /// Young's modulus of martensite E_M, Pa. 28 GPa: Dynalloy (approximate).
    pub e_martensite_pa: f64,
    /// Maximum recoverable (transformation) strain eps_L. 0.04: Dynalloy's strain for
    /// long-life use (4 %); the martensite is fully oriented by the bias stress (above the
    /// 70 MPa Dynalloy recommends for deforming the cold wire).
    pub eps_l: f64,
    /// Thermal expansion of austenite, 1/K. 11e-6: Dynalloy.
    pub alpha_austenite_per_k: f64,
    /// Thermal expansion of martensite, 1/K. 6.6e-6: Dynalloy.
    pub alpha_martensite_per_k: f64,
    /// Bias spring rate k, N/m. 500: assumption, sized with `spring_force_n` so that the
    /// stress goes from about 130 MPa (cold, extended) to 172 MPa (hot, contracted).
    pub spring_k_n_per_m: f64,
    /// Spring force F_0 at the wire's stress-free austenite length, N (the pre-tension that
    /// the linear stage sets; load disturbances change it). 8.85: assumption, puts the hot
    /// wire at Dynalloy's recommended maximum of 172 MPa.
    pub spring_force_n: f64,
    /// Resistivity of austenite, ohm m. 100e-8: Dynalloy (100 micro-ohm cm); with the default
    /// geometry 1.97 ohm, Dynalloy's 0.5 ohm/inch for 0.010" wire.
    pub rho_austenite_ohm_m: f64,
    /// Resistivity of martensite, ohm m. 110e-8: assumption. Dynalloy lists 80 micro-ohm cm,
    /// but that pair (80 M, 100 A) with the volume-conserving length change would make the
    /// resistance *rise* by about 20 % as the wire contracts, while biased actuator wires are
    /// generally reported to lose resistance as they contract (the basis of resistance
    /// self-sensing). 10 % above austenite gives a fall of about 12 % from cold to hot.
    /// Set 80e-8 for the datasheet pair.
    pub rho_martensite_ohm_m: f64,
    /// Relative temperature coefficient of both resistivities, 1/K. 5e-4: assumption (a
    /// small metallic coefficient; the datasheet gives none).
    pub rho_temp_coeff_per_k: f64,
    /// Largest current magnitude the plant accepts, A; beyond it the current is clamped and
    /// the sample flagged. 2.0: assumption (twice Dynalloy's 1 s-contraction current for
    /// 0.010" wire).
    pub max_current_a: f64,
    /// RMS of the strain measurement noise. 4e-4: the thesis camera's 0.04 mm RMS on 0.1 m
    /// (section 2.6). Scales with 1/length_m in the presets.
    pub strain_noise_rms: f64,
    /// Quantisation step of the strain measurement (0 = none). 1e-4: assumption, one camera
    /// pixel (1032 px across a field of view of about 10 mm, enough for the 4 mm stroke and
    /// the 1 mm marker: about 0.01 mm) on 0.1 m.
    pub strain_quantum: f64,
    /// RMS of the current measurement noise, A. 5e-4: assumption.
    pub current_noise_rms_a: f64,
    /// Quantisation step of the current measurement, A (0 = none). 1e-4: assumption.
    pub current_quantum_a: f64,
    /// RMS of the wire-voltage measurement noise, V. 1e-3: assumption.
    pub voltage_noise_rms_v: f64,
    /// Quantisation step of the wire-voltage measurement, V. 20 V / 2^16 = 3.05e-4: the
    /// thesis's Sensoray 626 16-bit ADC on +-10 V (section 2.5).
    pub voltage_quantum_v: f64,
    /// Correlation time of the cooling-rate fluctuation (an Ornstein-Uhlenbeck process), s.
    /// 4: assumption ("slow" air circulation, shorter than the 6 s thermal time constant).
    pub air_fluctuation_tau_s: f64,
    /// Longest integration substep, s. 1e-3: 1/6000 of the thermal time constant.
    pub max_substep_s: f64,
    // ---- The grains family (docs/plant.md, "The grains family"). Every field below is 0 in
    // the Preisach family's presets, and a field that is 0 is neither written nor required
    // (so those presets' parameters and snapshots are what they were before the family).
    /// Number of grains, an integer in [1, [`MAX_GRAINS`]]; 0 (the default) selects the
    /// Preisach family and every other `grain_*` field must then be 0. 128: assumption (enough
    /// for a smooth major loop, few enough that single grains show in a minor loop).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_count: f64,
    /// Seed of the grains' draw (an integer in [0, 2^53)): the wire's microstructure, not its
    /// noise, so it is a parameter and not the plant's seed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_seed: f64,
    /// Temperature width over which one grain transforms, K (> 0, below both windows'
    /// widths). 1.5: assumption.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_width_k: f64,
    /// Correlation in [0, 1) between a grain's heating and cooling temperatures (1 would keep
    /// the grains' order on both branches). 0.7: assumption (a grain's composition moves both).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_correlation: f64,
    /// Relative RMS, in [0, 0.4], of the grains' transformation strain along the wire (their
    /// orientation); a grain's Clausius-Clapeyron slope is `cc_slope_pa_per_k` over its
    /// relative strain, so the load shifts the grains by different amounts.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_orientation_rms: f64,
    /// Interaction between the grains, K: every grain's temperatures rise by this much times
    /// (f - 1/2), f the wire's austenite fraction (the elastic energy that transformed grains
    /// store in their neighbours: the more austenite, the harder the next grain transforms on
    /// heating and the easier on cooling). In [0, 20], below the windows' widths less the
    /// grain width.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_interaction_k: f64,
    /// Fastest rate at which a grain's transformed fraction moves, 1/s (> 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_rate_per_s: f64,
    /// Relative RMS, in [0, 0.5], of the grains' rate limits.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grain_rate_rms: f64,
    /// Multiplier, in (0, 10], of the free-air natural-convection coefficient (Churchill-Chu,
    /// air properties at the film temperature) for the grains family's convection: the
    /// shielding tube's effect. 0.74: the tube's 55 / 74 W/(m^2 K) at dT = 80 K.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub convection_factor: f64,
}

/// `true` for 0.0: the grains fields are left out of the Preisach family's parameters.
#[allow(clippy::trivially_copy_pass_by_ref)]
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The two plant families (docs/plant.md, "The two families").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// Liang-Rogers branches on a Preisach memory staircase: wiping-out and congruent minor
    /// loops in the effective temperature, by construction.
    Preisach,
    /// A wire of many grains, each with its own transformation temperatures, Clausius-Clapeyron
    /// slope and rate limit ([`Grains`]).
    Grains,
}

impl Family {
    /// The family's name: "preisach" or "grains".
    pub fn name(self) -> &'static str {
        match self {
            Family::Preisach => "preisach",
            Family::Grains => "grains",
        }
    }
}

impl Default for PlantParams {
    fn default() -> Self {
        Self::flexinol_90c()
    }
}

impl PlantParams {
    /// The default: a 0.254 mm x 10 cm Flexinol 90 C wire under a bias spring, driven from
    /// 150 to 500 mA (about 36 C to 130 C in steady state). Every value is documented on its
    /// field.
    pub fn flexinol_90c() -> Self {
        Self {
            length_m: 0.1,
            diameter_m: 0.254e-3,
            density_kg_m3: 6450.0,
            cp_j_per_kg_k: 836.8,
            latent_heat_j_per_kg: 24180.0,
            ambient_c: 21.0,
            reference_c: 20.0,
            h_ref_w_per_m2_k: 55.0,
            h_dt_ref_k: 80.0,
            h_exponent: 0.148,
            emissivity: 0.3,
            as_c: 90.0,
            af_c: 102.0,
            ms_c: 84.0,
            mf_c: 72.0,
            sigma_ref_pa: 172e6,
            cc_slope_pa_per_k: 7e6,
            e_austenite_pa: 75e9,
            e_martensite_pa: 28e9,
            eps_l: 0.04,
            alpha_austenite_per_k: 11e-6,
            alpha_martensite_per_k: 6.6e-6,
            spring_k_n_per_m: 500.0,
            spring_force_n: 8.85,
            rho_austenite_ohm_m: 100e-8,
            rho_martensite_ohm_m: 110e-8,
            rho_temp_coeff_per_k: 5e-4,
            max_current_a: 2.0,
            strain_noise_rms: 4e-4,
            strain_quantum: 1e-4,
            current_noise_rms_a: 5e-4,
            current_quantum_a: 1e-4,
            voltage_noise_rms_v: 1e-3,
            voltage_quantum_v: 20.0 / 65536.0,
            air_fluctuation_tau_s: 4.0,
            max_substep_s: 1e-3,
            grain_count: 0.0,
            grain_seed: 0.0,
            grain_width_k: 0.0,
            grain_correlation: 0.0,
            grain_orientation_rms: 0.0,
            grain_interaction_k: 0.0,
            grain_rate_per_s: 0.0,
            grain_rate_rms: 0.0,
            convection_factor: 0.0,
        }
    }

    /// The default wire with all four transformation temperatures 10 K higher (another batch
    /// or alloy: the controller identified on one wire meets another).
    pub fn flexinol_90c_plus10k() -> Self {
        let mut p = Self::flexinol_90c();
        p.as_c += 10.0;
        p.af_c += 10.0;
        p.ms_c += 10.0;
        p.mf_c += 10.0;
        p
    }

    /// A 0.152 mm (0.006") wire of the same alloy and length: spring force and rate scaled with
    /// the cross-section (same stresses), convection scaled as Morgan's `h ~ d^(3n - 1)`, so
    /// the transformation needs a bit more than half the current (steady state: heating
    /// 180-230 mA, cooling 195-150 mA).
    pub fn flexinol_90c_thin() -> Self {
        let base = Self::flexinol_90c();
        let d = 0.152e-3;
        let area_ratio = (d / base.diameter_m).powi(2);
        Self {
            diameter_m: d,
            spring_force_n: base.spring_force_n * area_ratio,
            spring_k_n_per_m: base.spring_k_n_per_m * area_ratio,
            h_ref_w_per_m2_k: base.h_ref_w_per_m2_k
                * (d / base.diameter_m).powf(3.0 * base.h_exponent - 1.0),
            max_current_a: 1.0,
            ..base
        }
    }

    /// The default wire with its thermal parameters 10 % off: convection 10 % stronger and
    /// specific heat 10 % lower (a controller using nominal thermal values meets model error).
    pub fn flexinol_90c_thermal10() -> Self {
        let mut p = Self::flexinol_90c();
        p.h_ref_w_per_m2_k *= 1.1;
        p.cp_j_per_kg_k *= 0.9;
        p
    }

    /// The grains family's 90 C wire: the default's geometry, spring, moduli and
    /// resistivities, 128 grains whose spread spans Dynalloy's transformation temperatures for
    /// the 90 C alloy (activation 88-98 C, relaxation 72-62 C), per-grain Clausius-Clapeyron
    /// slopes around 7 MPa/K, a rate limit per grain, and natural convection
    /// (Churchill-Chu) scaled by the tube (docs/plant.md, "The grains family").
    pub fn grains_90c() -> Self {
        Self {
            as_c: 88.0,
            af_c: 98.0,
            ms_c: 72.0,
            mf_c: 62.0,
            grain_count: 128.0,
            grain_seed: 1.0,
            grain_width_k: 1.5,
            grain_correlation: 0.7,
            grain_orientation_rms: 0.2,
            grain_interaction_k: 4.0,
            grain_rate_per_s: 2.5,
            grain_rate_rms: 0.3,
            convection_factor: 0.74,
            ..Self::flexinol_90c()
        }
    }

    /// [`Self::grains_90c`] with a wider grain spread (heating 84-104 C, cooling 78-56 C), a
    /// weak correlation between a grain's heating and cooling temperatures, stronger
    /// orientation scatter, slower grains and 256 of them (a coarser, less uniform batch).
    pub fn grains_90c_wide() -> Self {
        Self {
            as_c: 84.0,
            af_c: 104.0,
            ms_c: 78.0,
            mf_c: 56.0,
            grain_count: 256.0,
            grain_seed: 2.0,
            grain_correlation: 0.3,
            grain_orientation_rms: 0.3,
            grain_interaction_k: 6.0,
            grain_rate_per_s: 1.2,
            ..Self::grains_90c()
        }
    }

    /// The grains family's 70 C wire: Dynalloy's 70 C ("LT") alloy's transformation
    /// temperatures (activation 68-78 C, relaxation 52-42 C), 64 grains, otherwise as
    /// [`Self::grains_90c`].
    pub fn grains_70c() -> Self {
        Self {
            as_c: 68.0,
            af_c: 78.0,
            ms_c: 52.0,
            mf_c: 42.0,
            grain_count: 64.0,
            grain_seed: 3.0,
            ..Self::grains_90c()
        }
    }

    /// The family these parameters belong to: grains when `grain_count` > 0.
    pub fn family(&self) -> Family {
        if self.grain_count > 0.0 {
            Family::Grains
        } else {
            Family::Preisach
        }
    }

    /// The preset named `name` (one of [`PRESETS`]).
    pub fn preset(name: &str) -> Result<Self, Error> {
        match name {
            "flexinol_90c" => Ok(Self::flexinol_90c()),
            "flexinol_90c_plus10k" => Ok(Self::flexinol_90c_plus10k()),
            "flexinol_90c_thin" => Ok(Self::flexinol_90c_thin()),
            "flexinol_90c_thermal10" => Ok(Self::flexinol_90c_thermal10()),
            "grains_90c" => Ok(Self::grains_90c()),
            "grains_90c_wide" => Ok(Self::grains_90c_wide()),
            "grains_70c" => Ok(Self::grains_70c()),
            _ => Err(Error::InvalidInput(format!(
                "unknown plant preset '{name}', expected one of {}",
                PRESETS.join(", ")
            ))),
        }
    }

    /// Parses a JSON object holding every field; unknown or missing keys are errors, and the
    /// result is validated.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        let p: Self = crate::error::from_json_named("plant parameters", text, Error::Model)?;
        p.validate()?;
        Ok(p)
    }

    /// Cross-section `pi d^2 / 4` at the reference shape, m^2.
    #[inline]
    pub fn cross_section_m2(&self) -> f64 {
        PI * self.diameter_m * self.diameter_m / 4.0
    }

    /// Convective surface `pi d L_0`, m^2.
    #[inline]
    pub fn surface_m2(&self) -> f64 {
        PI * self.diameter_m * self.length_m
    }

    /// Heat capacity `m c_p`, J/K.
    #[inline]
    pub fn heat_capacity_j_per_k(&self) -> f64 {
        self.density_kg_m3 * self.cross_section_m2() * self.length_m * self.cp_j_per_kg_k
    }

    /// Checks every parameter; the error names the field, its value and the rule.
    pub fn validate(&self) -> Result<(), Error> {
        use SignRule::{Any, NonNegative, Positive};
        // Every field once, in the order the errors are reported: non-finite first, then the
        // sign rules.
        let fields = [
            ("length_m", self.length_m, Positive),
            ("diameter_m", self.diameter_m, Positive),
            ("density_kg_m3", self.density_kg_m3, Positive),
            ("cp_j_per_kg_k", self.cp_j_per_kg_k, Positive),
            (
                "latent_heat_j_per_kg",
                self.latent_heat_j_per_kg,
                NonNegative,
            ),
            ("ambient_c", self.ambient_c, Any),
            ("reference_c", self.reference_c, Any),
            ("h_ref_w_per_m2_k", self.h_ref_w_per_m2_k, NonNegative),
            ("h_dt_ref_k", self.h_dt_ref_k, Positive),
            ("h_exponent", self.h_exponent, Any),
            ("emissivity", self.emissivity, Any),
            ("as_c", self.as_c, Any),
            ("af_c", self.af_c, Any),
            ("ms_c", self.ms_c, Any),
            ("mf_c", self.mf_c, Any),
            ("sigma_ref_pa", self.sigma_ref_pa, Any),
            ("cc_slope_pa_per_k", self.cc_slope_pa_per_k, Positive),
            ("e_austenite_pa", self.e_austenite_pa, Positive),
            ("e_martensite_pa", self.e_martensite_pa, Positive),
            ("eps_l", self.eps_l, Any),
            ("spring_k_n_per_m", self.spring_k_n_per_m, NonNegative),
            ("spring_force_n", self.spring_force_n, NonNegative),
            (
                "alpha_austenite_per_k",
                self.alpha_austenite_per_k,
                NonNegative,
            ),
            (
                "alpha_martensite_per_k",
                self.alpha_martensite_per_k,
                NonNegative,
            ),
            ("rho_austenite_ohm_m", self.rho_austenite_ohm_m, Positive),
            ("rho_martensite_ohm_m", self.rho_martensite_ohm_m, Positive),
            ("rho_temp_coeff_per_k", self.rho_temp_coeff_per_k, Any),
            ("max_current_a", self.max_current_a, Positive),
            ("strain_noise_rms", self.strain_noise_rms, NonNegative),
            ("strain_quantum", self.strain_quantum, NonNegative),
            ("current_noise_rms_a", self.current_noise_rms_a, NonNegative),
            ("current_quantum_a", self.current_quantum_a, NonNegative),
            ("voltage_noise_rms_v", self.voltage_noise_rms_v, NonNegative),
            ("voltage_quantum_v", self.voltage_quantum_v, NonNegative),
            (
                "air_fluctuation_tau_s",
                self.air_fluctuation_tau_s,
                Positive,
            ),
            ("max_substep_s", self.max_substep_s, Any),
        ];
        for (name, v, _) in fields {
            if !v.is_finite() {
                return bad(name, v, "finite");
            }
        }
        for (name, v, rule) in fields {
            if rule == Positive && v <= 0.0 {
                return bad(name, v, "> 0");
            }
        }
        for (name, v, rule) in fields {
            if rule == NonNegative && v < 0.0 {
                return bad(name, v, ">= 0");
            }
        }
        if !(0.0..=1.0).contains(&self.h_exponent) {
            return bad("h_exponent", self.h_exponent, "in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.emissivity) {
            return bad("emissivity", self.emissivity, "in [0, 1]");
        }
        if !(0.0..=0.1).contains(&self.eps_l) {
            return bad("eps_l", self.eps_l, "in [0, 0.1]");
        }
        if self.rho_temp_coeff_per_k.abs() > 0.01 {
            return bad(
                "rho_temp_coeff_per_k",
                self.rho_temp_coeff_per_k,
                "within +-0.01 1/K",
            );
        }
        if !(-100.0..=200.0).contains(&self.ambient_c) {
            return bad("ambient_c", self.ambient_c, "in [-100, 200] C");
        }
        if !(1e-5..=0.1).contains(&self.max_substep_s) {
            return bad("max_substep_s", self.max_substep_s, "in [1e-5, 0.1] s");
        }
        // The dead band between the branches is what makes the factorised Preisach density
        // (and return-point memory without a crossing) well defined.
        if !(self.mf_c < self.ms_c && self.ms_c < self.as_c && self.as_c < self.af_c) {
            return Err(Error::InvalidInput(format!(
                "plant transformation temperatures must satisfy mf_c < ms_c < as_c < af_c, got \
                 mf_c={} ms_c={} as_c={} af_c={}",
                self.mf_c, self.ms_c, self.as_c, self.af_c
            )));
        }
        self.validate_grains()
    }

    /// The grains family's fields: all 0 in the Preisach family, in range in the grains one.
    fn validate_grains(&self) -> Result<(), Error> {
        // The family's fields as serialised (a 0 is left out, a non-finite value is null).
        let value = serde_json::to_value(self)
            .map_err(|e| Error::InvalidInput(format!("plant parameters: {e}")))?;
        let set = value
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(k, _)| k.starts_with("grain_") || *k == "convection_factor");
        for (name, v) in set {
            let v = v.as_f64().unwrap_or(f64::NAN);
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "finite and >= 0");
            }
            if self.family() == Family::Preisach {
                return bad(name, v, "0 unless grain_count > 0 (the grains family)");
            }
        }
        if self.family() == Family::Preisach {
            return Ok(());
        }
        let n = self.grain_count;
        if n.fract() != 0.0 || n > MAX_GRAINS as f64 {
            return bad(
                "grain_count",
                n,
                &format!("an integer in [1, {MAX_GRAINS}]"),
            );
        }
        if self.grain_seed.fract() != 0.0 || self.grain_seed >= 9.007_199_254_740_992e15 {
            return bad("grain_seed", self.grain_seed, "an integer in [0, 2^53)");
        }
        let narrowest = (self.af_c - self.as_c).min(self.ms_c - self.mf_c);
        if !(self.grain_width_k > 0.0 && self.grain_width_k < narrowest) {
            return bad(
                "grain_width_k",
                self.grain_width_k,
                &format!("> 0 and below the narrower window ({narrowest} K)"),
            );
        }
        let room = narrowest - self.grain_width_k;
        if !(self.grain_interaction_k <= 20.0 && self.grain_interaction_k < room) {
            return bad(
                "grain_interaction_k",
                self.grain_interaction_k,
                &format!("<= 20 and below the narrower window less the grain width ({room} K)"),
            );
        }
        let ranges = [
            ("grain_correlation", self.grain_correlation, 0.0, 0.999),
            (
                "grain_orientation_rms",
                self.grain_orientation_rms,
                0.0,
                0.4,
            ),
            ("grain_rate_rms", self.grain_rate_rms, 0.0, 0.5),
            ("grain_rate_per_s", self.grain_rate_per_s, 1e-3, 1e3),
            ("convection_factor", self.convection_factor, 1e-3, 10.0),
        ];
        for (name, v, lo, hi) in ranges {
            if !(lo..=hi).contains(&v) {
                return bad(name, v, &format!("in [{lo}, {hi}]"));
            }
        }
        Ok(())
    }
}

/// The error for parameter `name` of value `v` breaking `rule`.
fn bad(name: &str, v: f64, rule: &str) -> Result<(), Error> {
    Err(Error::InvalidInput(format!(
        "plant.{name} must be {rule}, got {v}"
    )))
}

/// The sign a parameter must have (besides being finite), for [`PlantParams::validate`].
#[derive(Clone, Copy, PartialEq, Eq)]
enum SignRule {
    Any,
    Positive,
    NonNegative,
}
