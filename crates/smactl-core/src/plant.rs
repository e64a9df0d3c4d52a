//! The simulated SMA wire (SPEC section 3): a physically based plant that is deliberately *not*
//! the controller's own model.
//!
//! Per substep (at most [`PlantParams::max_substep_s`], 1 ms by default) it integrates
//!
//! - heat: `m c_p dT/dt = I^2 R(xi, T, eps) - kappa h(dT) A_s dT - e s A_s (T^4 - T_a^4) - m H df/dt`
//!   with a natural-convection law `h(dT) = h_ref (|dT| / dT_ref)^n` (Morgan's correlation for
//!   thin cylinders, `Nu ~ Ra^n`; not the controller's `h0 + h2 T^2`), radiation, a cooling-rate
//!   multiplier `kappa` that disturbances change, and the latent heat `H` of the transformation
//!   (`f = 1 - xi` is the austenite fraction);
//! - phase: a rate-independent hysteresis in the *effective temperature*
//!   `u = T - (sigma - sigma_ref) / C` (Clausius-Clapeyron: stress raises every transformation
//!   temperature by `1/C` K per Pa). Its major loop is Liang-Rogers cosine kinetics; its minor
//!   loops come from the Preisach construction with a factorised density over a heating window
//!   `[A_s, A_f]` and a disjoint cooling window `[M_f, M_s]` (see [`Hysteresis`]), which gives
//!   return-point memory and wiping-out exactly: a reversal inside the dead band between the two
//!   branches changes nothing, and re-entering a branch continues where it left;
//! - mechanics: a bias spring `F = F_0 - k L_0 eps` in series with the wire, strain
//!   `eps = sigma / E(xi) + eps_L xi + alpha(xi) (T - T_ref)`, solved with the phase and the heat
//!   balance as one monotone scalar equation per substep (safeguarded Newton, see
//!   [`Plant::step`]);
//! - resistance `R = rho(xi, T) L_0 (1 + eps)^2 / A_0` (phase- and temperature-dependent
//!   resistivity, volume-conserving length change).
//!
//! Measurements carry Gaussian noise and quantisation (the thesis camera: 0.04 mm RMS on 10 cm,
//! section 2.6), from a seeded xoshiro256** generator, so a run is deterministic given its seed.
//! Disturbances (cooling-rate changes: the tube removed; load changes: the spring pre-tension
//! moved) are scheduled as timed [`Event`]s or applied at once. Every default parameter is
//! documented with its source on [`PlantParams`]; `docs/plant.md` has the derivation.
//!
//! That is the **Preisach family**. The **grains family** ([`Grains`], presets `grains_*`,
//! chosen by `grain_count` > 0 in the parameters) keeps the heat balance's form, the spring, the
//! resistance, the measurements and the disturbances, and replaces the phase and the convection:
//! a wire of up to [`MAX_GRAINS`] grains, each with its own transformation temperatures, its
//! own Clausius-Clapeyron slope (so the spring's stress moves the grains by different amounts
//! and the minor loops are not congruent), its own rate limit, and natural convection by the
//! Churchill-Chu correlation. One [`Plant`] serves both.

mod disturbance;
mod grains;
mod hysteresis;
mod params;
mod simulation;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_grains;

pub use crate::rng::Rng;
pub use disturbance::{Disturbance, Event};
pub use grains::Grains;
pub use hysteresis::{BranchPoint, Hysteresis, Windows};
pub use params::{Family, PlantParams};
pub use simulation::{Plant, PlantSample};

use std::f64::consts::PI;

/// Stefan-Boltzmann constant, W/(m^2 K^4) (CODATA 2018).
const STEFAN_BOLTZMANN: f64 = 5.670374419e-8;
/// Celsius to kelvin offset.
const KELVIN: f64 = 273.15;
/// Longest time one [`Plant::step`] call integrates; a longer `dt` is clamped and flagged.
pub const MAX_STEP_S: f64 = 60.0;
/// Temperatures are clamped into this range, C: the upper end is NiTi's melting point
/// (Dynalloy F1140: 1300 C), where the model (and the wire) has long stopped meaning anything.
pub const TEMPERATURE_RANGE_C: (f64, f64) = (-273.0, 1300.0);
/// Capacity of the hysteresis memory, in stored extrema (16 nested minor loops).
pub const MEMORY_CAPACITY: usize = 32;
/// Version of the snapshot format written by [`Plant::snapshot`].
pub const SNAPSHOT_FORMAT: u32 = 1;
/// Cooling multiplier of the convection with the shielding tube removed: Morgan's free-air
/// coefficient (about 78 W/(m^2 K) at dT = 80 K) over the shielded 55 is x1.43 in still air;
/// room drafts add to it, so x1.6 is used (an assumption: the thesis gives no number).
pub const TUBE_REMOVED_FACTOR: f64 = 1.6;
/// Relative RMS of the slow random fluctuation of the cooling rate with the tube removed
/// (an assumption, see [`TUBE_REMOVED_FACTOR`]).
pub const TUBE_REMOVED_FLUCTUATION: f64 = 0.15;
/// Names of the parameter presets, for [`PlantParams::preset`]: the Preisach family's, then
/// the grains family's.
pub const PRESETS: [&str; 7] = [
    "flexinol_90c",
    "flexinol_90c_plus10k",
    "flexinol_90c_thin",
    "flexinol_90c_thermal10",
    "grains_90c",
    "grains_90c_wide",
    "grains_70c",
];
/// Most grains a grains-family wire has (the size of its fixed per-grain arrays).
pub const MAX_GRAINS: usize = 256;
