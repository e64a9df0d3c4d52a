//! The PID baseline: strain error in, current out, the same clamp `[u_min, u_max]` as the MPC.
//!
//! Discrete PID after Astrom & Hagglund (*Advanced PID Control*, 2006, section 3.6), sampled at
//! `ts`:
//! - proportional on the error `e = r - y`;
//! - integral by forward Euler, with **back-calculation** anti-windup: the integrator is fed
//!   `(ts / tt) (u - v)`, the difference between the clamped and the unclamped output, so it
//!   stops growing while the output is saturated and unwinds with time constant `tt`;
//! - derivative **on the measurement** (no kick on setpoint steps) through a first-order filter
//!   of time constant `tf = td / n_filter`, discretised by backward differences (stable for
//!   any `tf >= 0`);
//! - a feedforward current added before the clamp (the hook for a bias current or a model
//!   inverse; 0 when unused).
//!
//! Bumpless switching: [`Pid::bumpless`] sets the integrator so that, for the present setpoint
//! and measurement, the output equals the current being applied now. [`Pid::retune`] takes new
//! gains the same way: the next output goes on from the present current, whatever the gains.
//!
//! Tuning: [`PidSettings::from_step_response`] is the IMC-PID rule for a first-order plus dead
//! time model (Rivera, Morari & Skogestad 1986; Seborg et al., *Process Dynamics and Control*,
//! table 12.1), with Skogestad's choice of the closed-loop time constant equal to the dead time
//! (SIMC, 2003) and half a sample added to the dead time for the zero-order hold.
//! [`fit_fopdt`] gets that model from a recorded step response (the two-point 28 % / 63 % method
//! of Smith 1972). The [`Default`] settings are that procedure applied to the synthetic wire (a
//! 0.37 -> 0.39 A step, in the middle of its heating transformation); docs/mpc.md has the
//! closed-loop numbers.
//!
//! The wire contracts when heated, so its gain from current to strain is negative and so is
//! `kp`. A non-finite setpoint, measurement or feedforward returns `u_min` with
//! [`PidStatus::InvalidInput`] and leaves the state untouched. Nothing allocates.

mod controller;
mod settings;
#[cfg(test)]
mod tests;
mod tuning;

pub use controller::{Pid, PidOutput, PidStatus};
pub use settings::{PidGains, PidSettings};
pub use tuning::{fit_fopdt, Fopdt};

use crate::error::Error;
use serde::{Deserialize, Serialize};
