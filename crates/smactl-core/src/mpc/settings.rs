//! The settings of the LM MPC: the horizons, the weights, the LM schedule and the extensions.

use super::{N2_MAX, NU_MAX};
use crate::error::Error;
use serde::{Deserialize, Serialize};

/// Most LM iterations per solve accepted by [`MpcSettings::validate`]: a settings file must not
/// be able to make one control step run without bound (the defaults use 6 and 8).
pub const MAX_ITER_MAX: usize = 100;

/// The damping matrix `D` of the LM step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Damping {
    /// `D = I`, as (2.40) is printed.
    Plain,
    /// `D = diag(Je'Je)` (Marquardt 1963), so the damping scales with the problem's units.
    Marquardt,
}

/// The first guess of the control vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialGuess {
    /// Every entry `u(k-1)`, clipped to the box (the natural reading of the thesis).
    Hold,
    /// Every entry the steady-state feedforward current `u_ff` (see the module docs).
    Feedforward,
    /// The cheapest of `u_ff`, `u(k-1)`, `u_min` and `u_max` (four cost evaluations; ties go
    /// to the earlier, so on a flat stretch the feedforward wins).
    Best,
}

/// Settings of the LM MPC. JSON form: every field, unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSettings {
    /// N1, the first predicted sample that is costed (>= 1).
    pub n1: usize,
    /// N2, the last predicted sample that is costed (N1 <= N2 <= [`N2_MAX`]).
    pub n2: usize,
    /// Nu, the number of free moves (1 ..= [`NU_MAX`]); later samples hold the last move.
    pub nu: usize,
    /// lambda, the weight of each move `Delta u` in (2.37) (>= 0).
    pub lambda: f64,
    /// mu0, the initial LM damping (> 0).
    pub mu0: f64,
    /// The factor mu is multiplied by on a rejected step and divided by on an accepted one (> 1).
    pub mu_factor: f64,
    /// q, the most LM iterations (trial steps) per solve (0 ..= [`MAX_ITER_MAX`]; 0: the first guess).
    pub max_iter: usize,
    /// Stop once the (normalised) cost is at or below this (the thesis's "minimum specified
    /// value"; 0 never stops early).
    pub tol: f64,
    /// Stop once an accepted step moves no entry of U by more than this, A (0: never).
    pub tol_step: f64,
    /// Lower current bound, A.
    pub u_min: f64,
    /// Upper current bound, A.
    pub u_max: f64,
    /// Sample time Ts of the prediction (2.38), s.
    pub ts: f64,
    /// LM damping matrix: `plain` (thesis) or `marquardt`.
    pub damping: Damping,
    /// Strain residuals are divided by this (1: SI, the thesis; > 0).
    pub y_scale: f64,
    /// Move residuals `lambda Delta u` are divided by this, A (1: SI, the thesis; > 0).
    pub u_scale: f64,
    /// Move blocking: each free move is held for this many samples (1: none, the thesis).
    pub block: usize,
    /// First guess of U: `hold`, `feedforward` or `best`.
    pub init: InitialGuess,
    /// Weight of the terminal residual `T* - T(k+N2)`, per kelvin, in the normalised cost
    /// (0: none, the thesis).
    pub terminal_weight: f64,
    /// Hold the predicted strain where, along a monotone stretch of the predicted temperature,
    /// the model moves against the wire's direction ([`Npm::major_direction`]): a physical
    /// wire never does, an identified model does at the start of FOR curves (the wire's
    /// temperature lagged the estimate while they were recorded) and where a minor loop is
    /// wiped out. Without it such a dip inside the horizon can outweigh the terminal term and
    /// hold the wire in the dead band (the thin wire's sine). Missing in JSON: false (the
    /// behaviour before the setting existed, so old logs replay).
    #[serde(default)]
    pub monotone: bool,
    /// Hold band, strain (0: none; the MPC presets have none, the controller's default has
    /// 2e-4). For a setpoint held over the horizon (`yd(k..k+N2)` all equal) that the model
    /// already meets within this at the previous solve's target ([`MpcInput::t_hold`]) or at
    /// the present temperature, the terminal target is that temperature (`u_ff` its steady
    /// current) instead of the feedforward's inverse. Inside a minor loop the branches are
    /// flat for the width of the dead band, so the inverse of a target a few 1e-5 away flips
    /// 10-20 K from one side to the other as the sensor noise moves the bias, and a held
    /// setpoint is a limit cycle with the current at its bounds. Keeping the last target, not
    /// the present temperature, gives the hold an anchor: the estimate does not walk with its
    /// own dithers. Missing in JSON: 0 (old logs replay).
    #[serde(default)]
    pub hold_band: f64,
}

impl MpcSettings {
    /// Section 2.9 as published: N1 = 2, N2 = 3, Nu = 2, lambda = 0.025, mu0 = 10 (x10 / /10),
    /// q = 6, Ts = 30 ms, u in [0.15, 0.5] A, plain damping, SI units, first guess u(k-1), no
    /// terminal term. The thesis does not state its stopping threshold: 0 (always q iterations).
    pub const fn thesis() -> Self {
        Self {
            n1: 2,
            n2: 3,
            nu: 2,
            lambda: 0.025,
            mu0: 10.0,
            mu_factor: 10.0,
            max_iter: 6,
            tol: 0.0,
            tol_step: 0.0,
            u_min: 0.15,
            u_max: 0.5,
            ts: 0.03,
            damping: Damping::Plain,
            y_scale: 1.0,
            u_scale: 1.0,
            block: 1,
            init: InitialGuess::Hold,
            terminal_weight: 0.0,
            monotone: false,
            hold_band: 0.0,
        }
    }

    /// Checks every field; the error names the field and the value.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |m: String| Err(Error::InvalidInput(format!("mpc.{m}")));
        if self.n1 < 1 || self.n1 > self.n2 || self.n2 > N2_MAX {
            return bad(format!(
                "n1/n2 must satisfy 1 <= n1 <= n2 <= {N2_MAX}, got n1 = {}, n2 = {}",
                self.n1, self.n2
            ));
        }
        if self.nu < 1 || self.nu > NU_MAX {
            return bad(format!("nu must be in 1..={NU_MAX}, got {}", self.nu));
        }
        if self.block < 1 || self.block > N2_MAX {
            return bad(format!("block must be in 1..={N2_MAX}, got {}", self.block));
        }
        if self.max_iter > MAX_ITER_MAX {
            return bad(format!(
                "max_iter must be in 0..={MAX_ITER_MAX}, got {}",
                self.max_iter
            ));
        }
        let nonneg = [
            ("lambda", self.lambda),
            ("tol", self.tol),
            ("tol_step", self.tol_step),
            ("terminal_weight", self.terminal_weight),
            ("hold_band", self.hold_band),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        let positive = [
            ("mu0", self.mu0),
            ("ts", self.ts),
            ("y_scale", self.y_scale),
            ("u_scale", self.u_scale),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.mu_factor.is_finite() && self.mu_factor > 1.0) {
            return bad(format!(
                "mu_factor must be finite and > 1, got {}",
                self.mu_factor
            ));
        }
        crate::error::current_bounds("mpc", self.u_min, self.u_max)
    }

    /// Parses the JSON object form; the error gives the path of the offending key.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        crate::error::settings_from_json("mpc settings", text, Self::validate)
    }
}

impl Default for MpcSettings {
    /// Settings that track over the whole range in both directions on the simulated wires
    /// (chosen by the grid search `mpc::tests::search` and measured by `mpc::tests::report`,
    /// numbers in docs/mpc.md): the thesis's Ts, bounds, N1, Nu, lambda and mu schedule, in
    /// normalised units (strain / 1e-3, current / 0.35 A), N2 = 6 (180 ms) with the two moves
    /// held 3 samples each, Marquardt damping, the feedforward first guess, and a terminal
    /// temperature term of 0.2 per kelvin.
    fn default() -> Self {
        Self {
            n1: 2,
            n2: 6,
            nu: 2,
            lambda: 0.025,
            mu0: 10.0,
            mu_factor: 10.0,
            max_iter: 8,
            tol: 1e-12,
            tol_step: 1e-7,
            u_min: 0.15,
            u_max: 0.5,
            ts: 0.03,
            damping: Damping::Marquardt,
            y_scale: 1e-3,
            u_scale: 0.35,
            block: 3,
            init: InitialGuess::Feedforward,
            terminal_weight: 0.2,
            monotone: true,
            hold_band: 0.0,
        }
    }
}
