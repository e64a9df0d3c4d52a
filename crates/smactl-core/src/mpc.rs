//! Levenberg-Marquardt model predictive control over the thermal model and the neural Preisach
//! model, (2.37)-(2.40).
//!
//! At each sample `k` the solver chooses the control vector `U = [u(k) .. u(k+Nu-1)]` that
//! minimises (2.37),
//! `J = sum_{j=N1..N2} (yd(k+j) - y_p(k+j))^2 + sum_{i<Nu} (lambda Delta u(k+i))^2`,
//! subject to `u_min <= u <= u_max`, with the prediction
//! - `T(k+j+1) = T(k+j) + Ts [u^2 R - h A l (T - T_a)] / (m c_p)` (2.38), from the current
//!   temperature estimate `T(k)`; with latent heat in the thermal model each step keeps the
//!   share [`ThermalParams::latent_factor`] of the model's strain secant over it says (the
//!   share held constant in the Jacobian, a Gauss-Newton approximation);
//! - `y_p(k+j) = NPM(T(k+j)) + bias` (2.39), the NPM stepping a *copy* of the hysteresis memory
//!   along the predicted temperatures, so reversals and wiping-out happen inside the prediction;
//! - `u(k+j) = U[min(j / block, Nu - 1)]` (move blocking; `block = 1` is the thesis's form).
//!
//! The LM update (2.40) is printed as `U <- U + (J'J + mu I)^-1 J' e`, which is a descent step
//! when `J` is the Jacobian of the *prediction* (`-de/dU`); here the Jacobian `Je = de/dU` of the
//! residual vector is formed and the step is `dU = -(Je'Je + mu D)^-1 Je' e`, the same thing with
//! the sign written out. `D = I` (`damping = plain`, the thesis) or `D = diag(Je'Je)`
//! (`damping = marquardt`, Marquardt's scaling, invariant to the units of `u`).
//!
//! # Units and the thesis's settings
//!
//! Residuals are normalised: strain errors are divided by `y_scale`, moves by `u_scale`. With
//! `y_scale = u_scale = 1` (the `thesis` preset) the cost is (2.37) in SI units, strain a
//! fraction and current in amperes; then `Je'Je` is about 1e-4 and `mu0 = 10` makes every LM
//! step about 1e-5 A: the controller barely moves (see docs/mpc.md for the measurements). The
//! [`Default`] settings use normalised units, a longer horizon with move blocking, a
//! feedforward first guess and a terminal temperature term; docs/mpc.md has the numbers.
//!
//! # Feedforward and terminal term
//!
//! On the flat parts of the hysteresis (above A_f on the cooling branch, below A_s on the
//! heating branch) `dy/dT = 0`, so the gradient of (2.37) vanishes and no gradient method moves
//! the current. The feedforward inverts the model's steady state on the active branch: the
//! temperature `T*` at which the NPM, stepped from the current memory straight to `T*` (which
//! is what any monotone path to `T*` gives, the model being rate independent), outputs
//! `yd(k+N2) - bias`, the nearest such temperature on the side the wire has to go; then the
//! current `u_ff` that holds the wire at `T*` (thermal steady state). A held setpoint the
//! model already meets within `hold_band` keeps `T* = T(k)`. `init = feedforward` starts LM
//! from `u_ff`; a `terminal_weight > 0` adds the residual `terminal_weight (T* - T(k+N2))` (per
//! kelvin, in the normalised cost), whose gradient never vanishes, so the wire heats or cools
//! at full rate across the dead band.
//!
//! # Constraints
//!
//! Box constraints by a projected LM with an active set: a variable at a bound whose descent
//! direction points out of the box is held fixed for the step (its row and column of the
//! damped normal equations replaced by the identity), the others take the LM step, and the
//! trial point is clipped to the box. A trial is accepted only if the cost decreases
//! (`mu /= mu_factor`), else rejected (`mu *= mu_factor`).
//!
//! # Faults
//!
//! [`Mpc::solve`] never panics and never returns a current outside `[u_min, u_max]`. A
//! non-finite or non-physical input (temperature, previous current, resistance, bias or any
//! setpoint used, `R <= 0`, no setpoint) returns `u = u_min` with
//! [`MpcStatus::InvalidInput`]; a prediction that is not finite at the first guess returns
//! `u = u_min` with [`MpcStatus::NonFinite`]. The caller treats both as a fault (the controller
//! zeroes the current).
//!
//! Nothing here allocates: the prediction runs on a stack copy of the memory and the normal
//! equations are `NU_MAX x NU_MAX` static matrices (unused dimensions are the identity).

use crate::error::Error;
use crate::mlp;
use crate::preisach::{Extremum, Memory, Npm};
use crate::thermal::ThermalParams;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Largest control horizon `Nu`; the normal equations are this size, padded with the identity.
pub const NU_MAX: usize = 8;

/// Largest prediction horizon `N2` (the work per solve is proportional to it).
pub const N2_MAX: usize = 2000;

/// A control vector, `Nu` meaningful entries padded to [`NU_MAX`].
pub type UVec = SVector<f64, NU_MAX>;

/// The (damped) normal-equation matrix.
type UMat = SMatrix<f64, NU_MAX, NU_MAX>;

/// Largest number of function evaluations of the feedforward's root search.
const INVERT_MAX_ITER: usize = 60;

/// Segments of the feedforward's scan for the nearest root (see `Mpc::invert`).
const INVERT_SCAN: usize = 24;

/// The root search stops when its bracket is narrower than this, C, or when the output is
/// within `INVERT_TOL_Y` of the target (strain): far below what the feedforward needs.
const INVERT_TOL_C: f64 = 1e-4;
const INVERT_TOL_Y: f64 = 1e-9;

/// `mu` is kept within these bounds so that repeated accepts or rejects cannot under- or
/// overflow it.
const MU_MIN: f64 = 1e-20;
const MU_MAX: f64 = 1e20;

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
    /// q, the most LM iterations (trial steps) per solve.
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
        if !(self.u_min.is_finite() && self.u_max.is_finite() && self.u_min < self.u_max) {
            return bad(format!(
                "u_min < u_max (both finite) is required, got u_min = {}, u_max = {}",
                self.u_min, self.u_max
            ));
        }
        Ok(())
    }

    /// Parses the JSON object form; the error gives the path of the offending key.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        let s: Self = crate::error::from_json_named("mpc settings", text, Error::InvalidInput)?;
        s.validate()?;
        Ok(s)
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

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpcStatus {
    /// The cost reached `tol`.
    CostTolerance,
    /// An accepted step moved less than `tol_step`.
    StepTolerance,
    /// The projected gradient is zero (a stationary point of the box-constrained problem).
    Stationary,
    /// `max_iter` iterations were used.
    MaxIterations,
    /// An input was non-finite or non-physical; `u = u_min`.
    InvalidInput,
    /// The prediction was not finite at the first guess; `u = u_min`.
    NonFinite,
}

impl MpcStatus {
    /// True for the statuses that mean the solver stopped at a (local) solution.
    #[inline]
    pub fn converged(self) -> bool {
        matches!(
            self,
            MpcStatus::CostTolerance | MpcStatus::StepTolerance | MpcStatus::Stationary
        )
    }

    /// True for the statuses the caller must treat as a fault.
    #[inline]
    pub fn is_fault(self) -> bool {
        matches!(self, MpcStatus::InvalidInput | MpcStatus::NonFinite)
    }

    /// The status's name, as in the JSON form.
    pub fn as_str(self) -> &'static str {
        match self {
            MpcStatus::CostTolerance => "cost_tolerance",
            MpcStatus::StepTolerance => "step_tolerance",
            MpcStatus::Stationary => "stationary",
            MpcStatus::MaxIterations => "max_iterations",
            MpcStatus::InvalidInput => "invalid_input",
            MpcStatus::NonFinite => "non_finite",
        }
    }
}

/// The state the prediction starts from, and the setpoints.
#[derive(Clone, Copy, Debug)]
pub struct MpcInput<'a> {
    /// Temperature estimate T(k), C.
    pub t: f64,
    /// The NPM memory at k (after the model was stepped to T(k)); the solver copies it.
    pub memory: &'a Memory,
    /// The current applied during the previous sample, u(k-1), A.
    pub u_prev: f64,
    /// Wire resistance R for the prediction, ohms.
    pub r: f64,
    /// Output correction added to every prediction (measured minus modelled strain).
    pub bias: f64,
    /// Setpoints from now on: `setpoints[j]` is the target of `y_p(k+j)`, the last entry
    /// holds beyond the slice. `[yd]` is the thesis's constant `yd(k)`.
    pub setpoints: &'a [f64],
    /// The temperature the previous solve aimed at for the same held setpoint, C (NaN:
    /// none). With [`MpcSettings::hold_band`], a held setpoint the model still meets there
    /// keeps it as the target (see [`Mpc::feedforward`]).
    pub t_hold: f64,
}

/// The result of one solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcSolution {
    /// The move to apply now, u(k), within `[u_min, u_max]`.
    pub u: f64,
    /// The whole control vector, `nu` entries, padded with the last one.
    pub u_vec: UVec,
    /// The normalised cost (2.37) at `u_vec` (NaN on a fault).
    pub cost: f64,
    /// LM iterations (trial steps) used.
    pub iterations: usize,
    /// True if the solver stopped at a (local) solution rather than at `max_iter`.
    pub converged: bool,
    /// Why it stopped.
    pub status: MpcStatus,
    /// Feedforward temperature target T*, C (NaN when neither the first guess nor the terminal
    /// term needs it).
    pub t_target: f64,
    /// Feedforward current u_ff, A, within the bounds (NaN when not computed).
    pub u_ff: f64,
}

/// One LM iteration, as reported by [`Mpc::solve_observed`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmIteration {
    /// 1-based iteration number.
    pub iteration: usize,
    /// The damping used for this trial step.
    pub mu: f64,
    /// The cost before the step.
    pub cost: f64,
    /// The cost at the (clipped) trial point (NaN if the step could not be computed).
    pub trial_cost: f64,
    /// Whether the trial was accepted (`trial_cost < cost`).
    pub accepted: bool,
}

/// Receives each residual of the prediction and its row of `Je = de/dU`.
trait Sink {
    fn add(&mut self, r: f64, row: &UVec);
}

/// Accumulates the cost and the normal equations `Je'Je`, `Je'e` on the fly.
struct Normal {
    cost: f64,
    a: UMat,
    g: UVec,
}

impl Normal {
    fn new() -> Self {
        Self {
            cost: 0.0,
            a: UMat::zeros(),
            g: UVec::zeros(),
        }
    }
}

impl Sink for Normal {
    #[inline]
    fn add(&mut self, r: f64, row: &UVec) {
        self.cost += r * r;
        self.a.ger(1.0, row, row, 1.0);
        self.g.axpy(r, row, 1.0);
    }
}

/// Accumulates the cost only.
struct CostOnly(f64);

impl Sink for CostOnly {
    #[inline]
    fn add(&mut self, r: f64, _row: &UVec) {
        self.0 += r * r;
    }
}

/// Writes residuals and rows into a caller slice (for tests and the reference comparison).
struct Rows<'a> {
    out: &'a mut [(f64, UVec)],
    n: usize,
}

impl Sink for Rows<'_> {
    fn add(&mut self, r: f64, row: &UVec) {
        if let Some(slot) = self.out.get_mut(self.n) {
            *slot = (r, *row);
        }
        self.n += 1;
    }
}

/// Most extrema created inside one prediction whose derivatives are tracked; older ones
/// (more than this many reversals within one horizon) are treated as fixed.
const ANCHORS: usize = 16;

/// Extrema created inside a prediction, with `dT/dU` and `dy/dU` at the moment they were the
/// running extremum: after a reversal at predicted sample j the branch is anchored at a point
/// that itself depends on U, and (2.20) carries that dependence into every later output.
struct Anchors {
    n: usize,
    key: [(u64, u64); ANCHORS],
    dt: [UVec; ANCHORS],
    dy: [UVec; ANCHORS],
}

impl Anchors {
    fn new() -> Self {
        Self {
            n: 0,
            key: [(0, 0); ANCHORS],
            dt: [UVec::zeros(); ANCHORS],
            dy: [UVec::zeros(); ANCHORS],
        }
    }

    fn insert(&mut self, e: &Extremum, dt: &UVec, dy: &UVec) {
        let k = self.n % ANCHORS;
        self.key[k] = (e.t.to_bits(), e.y.to_bits());
        self.dt[k] = *dt;
        self.dy[k] = *dy;
        self.n += 1;
    }

    fn get(&self, e: &Extremum) -> Option<(UVec, UVec)> {
        let key = (e.t.to_bits(), e.y.to_bits());
        (0..self.n.min(ANCHORS))
            .rev()
            .find(|&k| self.key[k] == key)
            .map(|k| (self.dt[k], self.dy[k]))
    }
}

/// One step of the monotone envelope (see [`MpcSettings::monotone`]): `(y, dy)` unless the
/// temperature kept its direction (`moved`, the sign of this step's change) and the strain
/// moved against `dir * moved`, in which case the envelope's last value and derivative are
/// held. `dir = 0` turns it off; a reversal of the temperature restarts it. A direction of
/// NaN in `env` is the start (the present output, [`monotone_start`]), which any first
/// move continues.
#[inline]
fn monotone_envelope(
    env: &mut Option<(f64, UVec, f64)>,
    y: f64,
    dy: UVec,
    moved: f64,
    dir: f64,
) -> (f64, UVec) {
    let out = match *env {
        Some((ye, dye, m)) if dir != 0.0 && moved != 0.0 && (m == moved || m.is_nan()) => {
            if (y - ye) * dir * moved < 0.0 {
                (ye, dye)
            } else {
                (y, dy)
            }
        }
        _ => (y, dy),
    };
    *env = Some((out.0, out.1, moved));
    out
}

/// The monotone envelope's start: the model's output at the present temperature (whose
/// derivative with respect to U is 0), so that the first predicted step is held too when it
/// moves against the wire. Without it a wipe-out on that step (the NPM's loops do not close:
/// up to 4e-3 strain on a random wire) set the envelope at the jump, and the horizon saw
/// only that the wire "loses" strain cooling out of a minor loop: a step stalled for 25 s
/// with the estimate dithering at the loop's lower end. `None` when the envelope is off.
#[inline]
fn monotone_start(npm: &Npm, mem: &Memory, t: f64, dir: f64) -> Option<(f64, UVec, f64)> {
    (dir != 0.0).then(|| (npm.step(&mut { *mem }, t), UVec::zeros(), f64::NAN))
}

/// Bitwise equality of two extrema.
#[inline]
fn same(a: &Extremum, b: &Extremum) -> bool {
    a.t.to_bits() == b.t.to_bits() && a.y.to_bits() == b.y.to_bits()
}

/// The part of `dy/dU` that comes through the anchor `(T_m, y_m)` of the active branch, (2.20)
/// with (2.22): `y = y_m + sum_i c_i(T_m) [f_i(T) - f_i(T_m)]`, so
/// `dy = dy_m - sum_i c_i f_i'(T_m) dT_m + sum_i c_i'(T_m) [f_i(T) - f_i(T_m)] dT_m`
/// (the `f_i'(T) dT` part is the branch slope, added by the caller).
fn anchor_terms(npm: &Npm, mem: &Memory, t: f64, e: &Extremum, dtm: &UVec, dym: &UVec) -> UVec {
    let act = npm.active(mem);
    let tab = npm.table(act.branch);
    let (p, w1, w2) = (
        act.pair,
        &tab.weights[act.pair.i1],
        &tab.weights[act.pair.i2],
    );
    let slope_m = p.c1 * mlp::slope(w1, e.t) + p.c2 * mlp::slope(w2, e.t);
    let mut k = -slope_m;
    let (first, last) = (tab.levels[0], tab.levels[tab.len() - 1]);
    if e.t > first && e.t < last && p.i2 == p.i1 + 1 {
        // Interior: c1 = (l2 - T_m) / (l2 - l1), c2 = (T_m - l1) / (l2 - l1).
        let inv = 1.0 / (tab.levels[p.i2] - tab.levels[p.i1]);
        let d1 = mlp::value(w1, t) - mlp::value(w1, e.t);
        let d2 = mlp::value(w2, t) - mlp::value(w2, e.t);
        k += (d2 - d1) * inv;
    }
    dym + dtm * k
}

/// The LM model predictive controller: validated settings. Stateless: every solve starts from
/// its inputs, so a solve is a pure function of them (same inputs, same bits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mpc {
    settings: MpcSettings,
}

impl Mpc {
    /// A controller with validated settings.
    pub fn new(settings: MpcSettings) -> Result<Self, Error> {
        settings.validate()?;
        Ok(Self { settings })
    }

    /// The settings.
    #[inline]
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// Number of residuals of one prediction: the costed samples, the moves, the terminal term.
    pub fn n_residuals(&self) -> usize {
        let s = &self.settings;
        s.n2 - s.n1 + 1 + s.nu + usize::from(s.terminal_weight > 0.0)
    }

    /// The index of the free move that acts during predicted sample `j` (u(k+j)).
    #[inline]
    fn move_index(&self, j: usize) -> usize {
        (j / self.settings.block).min(self.settings.nu - 1)
    }

    /// Setpoint for `y_p(k+j)`.
    #[inline]
    fn setpoint(sp: &[f64], j: usize) -> f64 {
        sp[j.min(sp.len() - 1)]
    }

    /// Whether the setpoint is held over the horizon (the same value up to `y_d(k+N2)`): only
    /// then does the hold band apply, since a moving reference reverses on purpose.
    #[inline]
    pub(crate) fn held(sp: &[f64], n2: usize) -> bool {
        sp[..sp.len().min(n2 + 1)].iter().all(|v| *v == sp[0])
    }

    /// Runs the prediction for control vector `u` and feeds each residual and its Jacobian row
    /// to `sink`. Forward-mode chain rule: `dT(k+j+1)/dU = a dT(k+j)/dU + b e_i` with
    /// `(a, b)` from [`ThermalParams::step_partials`], `dy/dU = (dy/dT) dT/dU`.
    fn predict<S: Sink>(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        (t_target, dir, span): (f64, f64, f64),
        sink: &mut S,
    ) {
        let s = &self.settings;
        let mut mem = *x.memory;
        let mut t = x.t;
        let mut dt = UVec::zeros();
        let inv_y = 1.0 / s.y_scale;
        // The running extremum and, once the prediction has moved it, its derivatives.
        let mut peak = mem.peak();
        let mut dpeak: Option<(UVec, UVec)> = None;
        let mut anchors = Anchors::new();
        // The monotone envelope: the last costed (y, dy/dU) and the sign of the temperature
        // step that produced it.
        let mut env = monotone_start(npm, &mem, t, dir);
        // The model's output at the present temperature, for the latent heat's secant.
        let mut y_prev = if span != 0.0 {
            npm.step(&mut { mem }, t)
        } else {
            f64::NAN
        };
        for j in 1..=s.n2 {
            let i = self.move_index(j - 1);
            let (next, a, b) = th.step_partials(t, u[i], x.r, s.ts);
            // Latent heat: the step shrinks by the factor f, held constant in the Jacobian.
            let f = if span != 0.0 {
                let dy = npm.step(&mut { mem }, next) - y_prev;
                th.latent_factor(next - t, dy, span)
            } else {
                1.0
            };
            let (next, a, b) = (t + (next - t) * f, 1.0 + (a - 1.0) * f, b * f);
            dt *= a;
            dt[i] += b;
            // The sign of the temperature step (0 when it did not move).
            let moved = f64::from(i8::from(next > t) - i8::from(next < t));
            t = next;
            let (y, slope) = npm.step_slope(&mut mem, t);
            y_prev = y;
            let top = mem.extrema().last().copied();
            // A reversal stores the previous running extremum: it keeps its derivatives.
            if let (Some(e), Some((dtp, dyp))) = (top, dpeak) {
                if same(&e, &peak) {
                    anchors.insert(&e, &dtp, &dyp);
                }
            }
            let mut dy = dt * slope;
            if let Some(e) = top {
                if let Some((dtm, dym)) = anchors.get(&e) {
                    dy += anchor_terms(npm, &mem, t, &e, &dtm, &dym);
                }
            }
            let p = mem.peak();
            if p.t.to_bits() == t.to_bits() && p.y.to_bits() == y.to_bits() {
                dpeak = Some((dt, dy));
            }
            peak = p;
            let (y, dy) = monotone_envelope(&mut env, y, dy, moved, dir);
            if j >= s.n1 {
                let yd = Self::setpoint(x.setpoints, j);
                let r = (yd - (y + x.bias)) * inv_y;
                sink.add(r, &(dy * -inv_y));
            }
        }
        let w = s.lambda / s.u_scale;
        for i in 0..s.nu {
            let prev = if i == 0 { x.u_prev } else { u[i - 1] };
            let mut row = UVec::zeros();
            row[i] = w;
            if i > 0 {
                row[i - 1] = -w;
            }
            sink.add(w * (u[i] - prev), &row);
        }
        if s.terminal_weight > 0.0 {
            let wt = s.terminal_weight;
            sink.add(wt * (t_target - t), &(dt * -wt));
        }
    }

    /// The residual vector `e` and its Jacobian rows `de/dU` at `u`, written as `(e_i, row_i)`
    /// into `out` (for tests and cross-checks; `t_target` is the terminal term's target,
    /// ignored when the term is off). Returns the number of residuals,
    /// [`Self::n_residuals`]; entries beyond `out.len()` are dropped.
    pub fn residuals(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        t_target: f64,
        out: &mut [(f64, UVec)],
    ) -> usize {
        if x.setpoints.is_empty() {
            return 0;
        }
        let mut rows = Rows { out, n: 0 };
        let shape = (t_target, self.direction(npm), Self::latent_span(npm, th));
        self.predict(npm, th, x, u, shape, &mut rows);
        rows.n
    }

    /// The normalised cost (2.37) at `u` (plus the terminal term when enabled).
    pub fn cost(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        t_target: f64,
    ) -> f64 {
        if x.setpoints.is_empty() {
            return f64::NAN;
        }
        let shape = (t_target, self.direction(npm), Self::latent_span(npm, th));
        self.cost_dir(npm, th, x, u, shape)
    }

    /// The model's cold-to-hot span ([`Npm::major_span`]) when the thermal model has latent
    /// heat, else 0 (no latent heat in the prediction).
    fn latent_span(npm: &Npm, th: &ThermalParams) -> f64 {
        if th.latent_heat_j_per_g > 0.0 {
            npm.major_span()
        } else {
            0.0
        }
    }

    /// The direction the monotone envelope enforces (0: off).
    fn direction(&self, npm: &Npm) -> f64 {
        if self.settings.monotone {
            npm.major_direction()
        } else {
            0.0
        }
    }

    /// The cost at `u`; `shape` is `(t_target, envelope direction, latent span)`.
    fn cost_dir(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        shape: (f64, f64, f64),
    ) -> f64 {
        let mut c = CostOnly(0.0);
        self.predict(npm, th, x, u, shape, &mut c);
        c.0
    }

    /// The normal equations at `u` (see [`Self::cost_dir`] for `shape`).
    fn normal(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        shape: (f64, f64, f64),
    ) -> Normal {
        let mut n = Normal::new();
        self.predict(npm, th, x, u, shape, &mut n);
        n
    }

    /// The feedforward `(T*, u_ff)` of `x`, from its present temperature `t`: the temperature
    /// nearest `t` at which the NPM, stepped from `x.memory` straight to it, outputs the
    /// target `y_target = yd(k+N2) - bias`, on the side of `t` the wire has to go
    /// ([`Npm::major_direction`]: heating when the target asks for the strain heating gives),
    /// within the steady states reachable inside the current bounds (`Self::invert`: a scan,
    /// then Illinois regula falsi to 1e-4 C or 1e-9 strain); if `y_target` is out of reach
    /// there, the end of the reachable range on that side. Then the steady current holding
    /// the wire at `T*`, clipped to the bounds. When the setpoint is held over the horizon and
    /// the output at the last target `x.t_hold`, or else at `t`, is already within
    /// [`MpcSettings::hold_band`] of `y_target`, `T*` is that temperature. `(NaN, NaN)` if
    /// there is no setpoint, `t` is not finite, `r` is not finite and positive, or the model
    /// or the reachable range is not finite where it is evaluated.
    ///
    /// One side only, because the other can hold a root no wire has: wiping out a minor loop
    /// jumps the NPM's output back to the outer branch (up to ~1.5e-3 strain), so a few kelvin
    /// of cooling can "give" less strain, and the feedforward aimed the wire away from its
    /// target (with a hold band on, a step on `flexinol_90c_thermal10` held 1.3e-3 off for
    /// 15 s).
    pub fn feedforward(&self, npm: &Npm, th: &ThermalParams, x: &MpcInput<'_>) -> (f64, f64) {
        let s = &self.settings;
        if x.setpoints.is_empty() || !(x.r.is_finite() && x.r > 0.0) {
            return (f64::NAN, f64::NAN);
        }
        let (t, r) = (x.t, x.r);
        let y_target = Self::setpoint(x.setpoints, s.n2) - x.bias;
        let hold_band = if Self::held(x.setpoints, s.n2) {
            s.hold_band
        } else {
            0.0
        };
        let out = |temp: f64| {
            let mut m = *x.memory;
            npm.step(&mut m, temp) - y_target
        };
        let f_here = out(t);
        if !(f_here.is_finite() && t.is_finite()) {
            return (f64::NAN, f64::NAN);
        }
        let f_hold = if hold_band > 0.0 && x.t_hold.is_finite() {
            out(x.t_hold)
        } else {
            f64::NAN
        };
        let t_star = if f_hold.abs() <= hold_band {
            x.t_hold
        } else if f_here.abs() <= hold_band {
            t
        } else {
            let cold = th.steady_state(s.u_min.max(0.0), r);
            let hot = th.steady_state(s.u_max, r);
            if !(cold.is_finite() && hot.is_finite()) {
                return (f64::NAN, f64::NAN);
            }
            let here = t.clamp(cold.min(hot), hot.max(cold));
            let heat = f_here * npm.major_direction() < 0.0;
            // The output at T(k) is known already unless T(k) was outside the range.
            let f_start = if here == t { f_here } else { out(here) };
            match Self::invert(&out, (here, f_start), if heat { hot } else { cold }) {
                Some(v) => v,
                None => return (f64::NAN, f64::NAN),
            }
        };
        let u_ff = th.steady_current(t_star, r).clamp(s.u_min, s.u_max);
        (t_star, u_ff)
    }

    /// The root of `out` nearest `start = (from, out(from))` on the way to `to`: the first sign change on a scan of
    /// [`INVERT_SCAN`] equal segments, refined by Illinois regula falsi; without one, `to` (a
    /// wire goes on moving the way it has to until the bounds stop it: a target out of the
    /// model's reach, as an output correction makes it when the model is off, asks for the
    /// bound). `None` if a value is not finite. A scan, not a bracket of the ends: an
    /// identified model is not monotone beyond the range it was identified over (a random
    /// wire's FOD curves fell to -0.007 strain 3 K below it), so the ends of the reachable
    /// range can have the same sign around a root.
    fn invert(out: &impl Fn(f64) -> f64, start: (f64, f64), to: f64) -> Option<f64> {
        let (from, mut fa) = start;
        let mut a = from;
        for i in 1..=INVERT_SCAN {
            if !fa.is_finite() {
                return None;
            }
            if fa == 0.0 {
                return Some(a);
            }
            let b = if i == INVERT_SCAN {
                to
            } else {
                from + (to - from) * (i as f64 / INVERT_SCAN as f64)
            };
            let fb = out(b);
            if fb.is_finite() && (fb > 0.0) != (fa > 0.0) {
                return Some(Self::refine(out, a, fa, b, fb));
            }
            (a, fa) = (b, fb);
        }
        fa.is_finite().then_some(to)
    }

    /// Illinois regula falsi on a bracket `[a, b]` whose values `fa`, `fb` differ in sign.
    fn refine(out: &impl Fn(f64) -> f64, mut a: f64, mut fa: f64, mut b: f64, mut fb: f64) -> f64 {
        for _ in 0..INVERT_MAX_ITER {
            let c = b - fb * (b - a) / (fb - fa);
            let fc = out(c);
            if (fc > 0.0) != (fb > 0.0) {
                a = b;
                fa = fb;
            } else {
                // Illinois: halve the stale end's value so the bracket shrinks from both sides.
                fa *= 0.5;
            }
            b = c;
            fb = fc;
            if fc.abs() <= INVERT_TOL_Y || (b - a).abs() <= INVERT_TOL_C {
                break;
            }
        }
        b
    }

    fn fault(&self, status: MpcStatus) -> MpcSolution {
        let s = &self.settings;
        MpcSolution {
            u: s.u_min,
            u_vec: UVec::repeat(s.u_min),
            cost: f64::NAN,
            iterations: 0,
            converged: false,
            status,
            t_target: f64::NAN,
            u_ff: f64::NAN,
        }
    }

    fn inputs_ok(&self, x: &MpcInput<'_>) -> bool {
        let used = x.setpoints.len().min(self.settings.n2 + 1);
        x.t.is_finite()
            && x.u_prev.is_finite()
            && x.r.is_finite()
            && x.r > 0.0
            && x.bias.is_finite()
            && !x.setpoints.is_empty()
            && x.setpoints[..used].iter().all(|v| v.is_finite())
    }

    /// One MPC solve: the control vector minimising (2.37) within the bounds, by LM (2.40).
    /// Never panics; `u` is always within `[u_min, u_max]`; see the module docs for faults.
    #[inline]
    pub fn solve(&self, npm: &Npm, th: &ThermalParams, x: &MpcInput<'_>) -> MpcSolution {
        self.solve_observed(npm, th, x, |_| {})
    }

    /// [`Self::solve`], reporting every LM iteration to `observe` (diagnostics and tests).
    pub fn solve_observed<F: FnMut(&LmIteration)>(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        mut observe: F,
    ) -> MpcSolution {
        let s = &self.settings;
        if !self.inputs_ok(x) {
            return self.fault(MpcStatus::InvalidInput);
        }
        let nu = s.nu;
        let clip = |v: f64| v.clamp(s.u_min, s.u_max);
        let fill = |v: f64| {
            let mut u = UVec::zeros();
            u.rows_mut(0, nu).fill(v);
            u
        };
        let hold = clip(x.u_prev);
        let dir = self.direction(npm);
        let need_ff = s.init != InitialGuess::Hold || s.terminal_weight > 0.0;
        let (t_target, u_ff) = if need_ff {
            self.feedforward(npm, th, x)
        } else {
            (f64::NAN, f64::NAN)
        };
        // Without a finite target the terminal term is dropped (its residual would be NaN).
        let t_term = if t_target.is_finite() { t_target } else { x.t };
        let shape = (t_term, dir, Self::latent_span(npm, th));
        let mut u = match s.init {
            InitialGuess::Hold => fill(hold),
            InitialGuess::Feedforward => fill(if u_ff.is_finite() { u_ff } else { hold }),
            InitialGuess::Best => {
                // u_ff first: on a flat stretch every candidate costs the same, and the
                // feedforward is then the one that moves the wire toward the target.
                let mut best = fill(hold);
                let mut best_cost = f64::NAN;
                for c in [u_ff, hold, s.u_min, s.u_max] {
                    if !c.is_finite() {
                        continue;
                    }
                    let cand = fill(c);
                    let cost = self.cost_dir(npm, th, x, &cand, shape);
                    if cost.is_finite() && (best_cost.is_nan() || cost < best_cost) {
                        best = cand;
                        best_cost = cost;
                    }
                }
                best
            }
        };
        let mut cur = self.normal(npm, th, x, &u, shape);
        if !cur.cost.is_finite() {
            let mut f = self.fault(MpcStatus::NonFinite);
            f.t_target = t_target;
            f.u_ff = u_ff;
            return f;
        }
        let mut mu = s.mu0;
        let mut iterations = 0;
        let mut status = MpcStatus::MaxIterations;
        if cur.cost <= s.tol {
            status = MpcStatus::CostTolerance;
        } else {
            while iterations < s.max_iter {
                // Active set: bound variables whose descent direction (-g) leaves the box.
                let mut free = [false; NU_MAX];
                let mut any_grad = false;
                for i in 0..nu {
                    let out_lo = u[i] <= s.u_min && cur.g[i] > 0.0;
                    let out_hi = u[i] >= s.u_max && cur.g[i] < 0.0;
                    free[i] = !(out_lo || out_hi);
                    any_grad |= free[i] && cur.g[i] != 0.0;
                }
                if !any_grad {
                    status = MpcStatus::Stationary;
                    break;
                }
                let mut m = cur.a;
                let mut rhs = -cur.g;
                for i in 0..NU_MAX {
                    if i < nu && free[i] {
                        let d = match s.damping {
                            Damping::Plain => 1.0,
                            // A zero diagonal has a zero gradient too; the floor keeps M regular.
                            Damping::Marquardt => cur.a[(i, i)].max(f64::MIN_POSITIVE),
                        };
                        m[(i, i)] += mu * d;
                    } else {
                        m.row_mut(i).fill(0.0);
                        m.column_mut(i).fill(0.0);
                        m[(i, i)] = 1.0;
                        rhs[i] = 0.0;
                    }
                }
                iterations += 1;
                let step = match m.cholesky() {
                    Some(ch) => ch.solve(&rhs),
                    None => UVec::repeat(f64::NAN),
                };
                let mut trial = u;
                for i in 0..nu {
                    trial[i] = clip(u[i] + step[i]);
                }
                let next = if step.iter().all(|v| v.is_finite()) {
                    Some(self.normal(npm, th, x, &trial, shape))
                } else {
                    None
                };
                let trial_cost = next.as_ref().map_or(f64::NAN, |n| n.cost);
                observe(&LmIteration {
                    iteration: iterations,
                    mu,
                    cost: cur.cost,
                    trial_cost,
                    accepted: trial_cost < cur.cost,
                });
                match next {
                    Some(n) if n.cost < cur.cost => {
                        let moved = (trial - u).amax();
                        u = trial;
                        cur = n;
                        mu = (mu / s.mu_factor).max(MU_MIN);
                        if cur.cost <= s.tol {
                            status = MpcStatus::CostTolerance;
                            break;
                        }
                        if moved <= s.tol_step {
                            status = MpcStatus::StepTolerance;
                            break;
                        }
                    }
                    _ => mu = (mu * s.mu_factor).min(MU_MAX),
                }
            }
        }
        // Pad with the last move; a final clip makes the bound a guarantee, not a hope.
        let last = u[nu - 1];
        for i in 0..NU_MAX {
            u[i] = clip(if i < nu { u[i] } else { last });
        }
        MpcSolution {
            u: u[0],
            u_vec: u,
            cost: cur.cost,
            iterations,
            converged: status.converged(),
            status,
            t_target,
            u_ff,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preisach::tests::synthetic;
    use proptest::prelude::*;

    /// A closed-loop run: the "true" plant (NPM + thermal model, possibly mismatched), the
    /// controller's own model driven open loop by the applied current, and the bias estimate
    /// `measured - modelled strain`.
    pub(super) struct Run {
        /// Tracking error `r(k) - y_true(k)` at every sample.
        pub err: Vec<f64>,
        /// Applied currents.
        pub u: Vec<f64>,
        /// True strain.
        pub y: Vec<f64>,
        /// Per-sample solver statuses.
        pub status: Vec<MpcStatus>,
    }

    impl Run {
        pub fn rms(&self) -> f64 {
            (self.err.iter().map(|e| e * e).sum::<f64>() / self.err.len() as f64).sqrt()
        }
        /// RMS from sample `from` on.
        pub fn rms_from(&self, from: usize) -> f64 {
            let v = &self.err[from.min(self.err.len() - 1)..];
            (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
        }
        /// RMS over the second half of each `seg`-sample segment (the settled part of steps).
        pub fn rms_settled(&self, seg: usize) -> f64 {
            let v: Vec<f64> = self
                .err
                .iter()
                .enumerate()
                .filter(|(k, _)| k % seg >= seg / 2)
                .map(|(_, e)| *e)
                .collect();
            (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
        }
    }

    /// Simulates `duration` seconds of closed loop on reference `r(t)`.
    pub(super) fn closed_loop(
        mpc: &Mpc,
        npm: &Npm,
        plant_th: &ThermalParams,
        bias_alpha: f64,
        preview: bool,
        duration: f64,
        reference: &dyn Fn(f64) -> f64,
    ) -> Run {
        let npm = npm.clone();
        let model_th = ThermalParams::thesis();
        let s = *mpc.settings();
        let r_ohm = model_th.resistance_ohm;
        let ts = s.ts;
        let mut t_true = plant_th.steady_state(s.u_min, plant_th.resistance_ohm);
        let mut t_est = model_th.steady_state(s.u_min, r_ohm);
        let mut mem_true = npm.init(t_true);
        let mut mem_model = npm.init(t_est);
        let mut y_true = npm.step(&mut mem_true, t_true);
        let mut y_model = npm.step(&mut mem_model, t_est);
        let mut u_prev = s.u_min;
        let n = (duration / ts).round() as usize;
        let mut run = Run {
            err: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            status: Vec::with_capacity(n),
        };
        let mut sp = vec![0.0; s.n2 + 1];
        let mut bias = 0.0;
        for k in 0..n {
            let now = k as f64 * ts;
            let len = if preview { s.n2 + 1 } else { 1 };
            for (j, v) in sp.iter_mut().enumerate().take(len) {
                *v = reference(now + j as f64 * ts);
            }
            // First-order filter of the output disagreement (alpha = 1: raw; 0: no correction).
            bias += bias_alpha * ((y_true - y_model) - bias);
            let x = MpcInput {
                t: t_est,
                memory: &mem_model,
                u_prev,
                r: r_ohm,
                bias,
                setpoints: &sp[..len],
                t_hold: f64::NAN,
            };
            let sol = mpc.solve(&npm, &model_th, &x);
            run.err.push(sp[0] - y_true);
            run.y.push(y_true);
            run.u.push(sol.u);
            run.status.push(sol.status);
            t_true = plant_th.step(t_true, sol.u, plant_th.resistance_ohm, ts);
            y_true = npm.step(&mut mem_true, t_true);
            t_est = model_th.step(t_est, sol.u, r_ohm, ts);
            y_model = npm.step(&mut mem_model, t_est);
            u_prev = sol.u;
        }
        run
    }

    /// The synthetic wire of [`synthetic`] with transformations `k` times as steep, so that the
    /// dead bands between the branches are flatter (dy/dT there smaller by orders of magnitude).
    pub(super) fn steep(k: f64) -> Npm {
        use crate::mlp::{logsig, Weights};
        use crate::preisach::CurveTable;
        let levels: Vec<f64> = (0..13).map(|i| 30.0 + 8.0 * i as f64).collect();
        let (a1, a2, c) = (0.3 * k, 0.2 * k, 0.25 * k);
        let foa: Vec<Weights> = levels
            .iter()
            .map(|&l| {
                let start = 0.04 * (1.0 - logsig(c * (l - 65.0)));
                Weights::from([
                    a1,
                    a2,
                    -a1 * 85.0,
                    -a2 * 90.0,
                    -start * 0.7,
                    -start * 0.3,
                    start,
                ])
            })
            .collect();
        let fod: Vec<Weights> = levels
            .iter()
            .map(|&l| {
                let gap = 0.04 * logsig(c * (l - 85.0));
                Weights::from([
                    -a1,
                    -a2,
                    a1 * 65.0,
                    a2 * 60.0,
                    gap * 0.7,
                    gap * 0.3,
                    0.04 - gap,
                ])
            })
            .collect();
        Npm::new(
            CurveTable::new("foa", levels.clone(), foa).unwrap(),
            CurveTable::new("fod", levels, fod).unwrap(),
            0.0,
        )
        .unwrap()
    }

    #[test]
    fn steep_one_is_the_synthetic_wire() {
        assert_eq!(steep(1.0), synthetic());
    }

    /// Steps across the whole range, both directions, 10 s each.
    pub(super) const STEPS: [f64; 8] = [0.03, 0.01, 0.035, 0.005, 0.025, 0.002, 0.038, 0.015];
    pub(super) const STEP_S: f64 = 10.0;

    pub(super) fn steps(t: f64) -> f64 {
        STEPS[((t / STEP_S) as usize).min(STEPS.len() - 1)]
    }

    pub(super) fn sine(t: f64) -> f64 {
        0.02 + 0.015 * (2.0 * std::f64::consts::PI * 0.05 * t).sin()
    }

    pub(super) fn mismatched() -> ThermalParams {
        ThermalParams {
            h0: 55.0 * 1.1,
            ..ThermalParams::thesis()
        }
    }

    /// Grid search over the extensions (exploration; `MPC_SEARCH=1 cargo test -p smactl-core
    /// --release mpc::tests::search -- --ignored --nocapture`). Score: RMS over every
    /// scenario of the settled step error, the sine error and the sine-with-preview error.
    #[test]
    #[ignore]
    fn search() {
        let d = MpcSettings::default();
        let exact = ThermalParams::thesis();
        let plants = [
            (exact, 0.0),
            (mismatched(), 1.0),
            (mismatched(), 0.2),
            (ThermalParams { h0: 49.5, ..exact }, 0.2),
            (
                ThermalParams {
                    resistance_ohm: 2.1,
                    ..exact
                },
                0.2,
            ),
        ];
        let wires = [steep(1.0), steep(2.0)];
        let seg = (STEP_S / 0.03).round() as usize;
        let from = (20.0 / 0.03) as usize;
        let mut out = Vec::new();
        for (n2, nu, block) in [(3, 2, 1), (6, 2, 3), (10, 2, 5), (20, 2, 10), (30, 3, 10)] {
            for init in [InitialGuess::Feedforward, InitialGuess::Best] {
                for tw in [0.0, 0.05, 0.2, 0.5] {
                    for damping in [Damping::Plain, Damping::Marquardt] {
                        let s = MpcSettings {
                            n2,
                            nu,
                            block,
                            init,
                            terminal_weight: tw,
                            damping,
                            ..d
                        };
                        let mpc = Mpc::new(s).unwrap();
                        let mut parts = [0.0f64; 3];
                        let mut worst = 0.0f64;
                        for npm in &wires {
                            for (p, a) in &plants {
                                let st = closed_loop(&mpc, npm, p, *a, false, 80.0, &steps)
                                    .rms_settled(seg);
                                let sn = closed_loop(&mpc, npm, p, *a, false, 80.0, &sine)
                                    .rms_from(from);
                                let sp =
                                    closed_loop(&mpc, npm, p, *a, true, 80.0, &sine).rms_from(from);
                                parts[0] += st * st / 10.0;
                                parts[1] += sn * sn / 10.0;
                                parts[2] += sp * sp / 10.0;
                                worst = worst.max(st).max(sn).max(sp);
                            }
                        }
                        let score = ((parts[0] + parts[1] + parts[2]) / 3.0).sqrt();
                        let line = format!(
                            "score {score:.5} steps {:.5} sine {:.5} preview {:.5} worst {worst:.5} | n2={n2} nu={nu} block={block} {init:?} tw={tw} {damping:?}",
                            parts[0].sqrt(), parts[1].sqrt(), parts[2].sqrt()
                        );
                        println!("{line}");
                        out.push((score, line));
                    }
                }
            }
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        println!("---- best");
        for (_, l) in out.iter().take(15) {
            println!("{l}");
        }
    }

    /// The PID baseline in the same loop (bias and preview do not apply).
    pub(super) fn closed_loop_pid(
        pid: &crate::pid::PidSettings,
        npm: &Npm,
        plant_th: &ThermalParams,
        duration: f64,
        reference: &dyn Fn(f64) -> f64,
    ) -> Run {
        let mut pid = crate::pid::Pid::new(*pid).unwrap();
        let ts = pid.settings().ts;
        let mut t = plant_th.steady_state(pid.settings().u_min, plant_th.resistance_ohm);
        let mut mem = npm.init(t);
        let mut y = npm.step(&mut mem, t);
        let n = (duration / ts).round() as usize;
        let mut run = Run {
            err: vec![],
            u: vec![],
            y: vec![],
            status: vec![],
        };
        for k in 0..n {
            let sp = reference(k as f64 * ts);
            let u = pid.step(sp, y, 0.0).u;
            run.err.push(sp - y);
            run.y.push(y);
            run.u.push(u);
            run.status.push(MpcStatus::MaxIterations);
            t = plant_th.step(t, u, plant_th.resistance_ohm, ts);
            y = npm.step(&mut mem, t);
        }
        run
    }

    /// RMS over the last `tail` samples of each `seg`-sample segment (steady state of steps).
    fn rms_tails(run: &Run, seg: usize, tail: usize) -> f64 {
        let v: Vec<f64> = run
            .err
            .chunks(seg)
            .filter(|c| c.len() == seg)
            .flat_map(|c| c[seg - tail..].to_vec())
            .collect();
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// The table of docs/mpc.md: RMS tracking errors of the presets, the extensions one by one,
    /// and the PID baseline, on both wires, exact and mismatched plants. Run with
    /// `cargo test -p smactl-core --release mpc::tests::report -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn report() {
        let d = MpcSettings::default();
        let t = MpcSettings::thesis();
        let norm = MpcSettings {
            y_scale: 1e-3,
            u_scale: 0.35,
            ..t
        };
        let cands: Vec<(&str, Option<MpcSettings>)> = vec![
            ("thesis (SI, as published)", Some(t)),
            ("thesis + normalised units", Some(norm)),
            (
                "  + feedforward start",
                Some(MpcSettings {
                    init: InitialGuess::Feedforward,
                    ..norm
                }),
            ),
            (
                "  + terminal term (0.2/K)",
                Some(MpcSettings {
                    init: InitialGuess::Feedforward,
                    terminal_weight: 0.2,
                    ..norm
                }),
            ),
            ("default", Some(d)),
            (
                "default, no terminal term",
                Some(MpcSettings {
                    terminal_weight: 0.0,
                    ..d
                }),
            ),
            (
                "default, hold start",
                Some(MpcSettings {
                    init: InitialGuess::Hold,
                    ..d
                }),
            ),
            (
                "default, best-of-4 start",
                Some(MpcSettings {
                    init: InitialGuess::Best,
                    ..d
                }),
            ),
            (
                "default, plain damping",
                Some(MpcSettings {
                    damping: Damping::Plain,
                    ..d
                }),
            ),
            (
                "default, N2=3, no blocking",
                Some(MpcSettings {
                    n2: 3,
                    block: 1,
                    ..d
                }),
            ),
            (
                "default, N2=30 Nu=3 block=10",
                Some(MpcSettings {
                    n2: 30,
                    nu: 3,
                    block: 10,
                    ..d
                }),
            ),
            ("PID (IMC tuning)", None),
        ];
        let seg = (STEP_S / 0.03).round() as usize;
        let tail = (3.0 / 0.03) as usize;
        let from = (20.0 / 0.03) as usize;
        for k in [1.0, 2.0] {
            let npm = steep(k);
            println!("\nwire: steepness {k}");
            println!(
                "| settings | plant | steps RMS | steps, last 3 s | sine RMS | sine, preview |"
            );
            println!("| --- | --- | --- | --- | --- | --- |");
            for (name, s) in &cands {
                for (pname, p, alpha) in [
                    ("exact", ThermalParams::thesis(), 0.0),
                    ("h0 +10 %, bias", mismatched(), 0.2),
                ] {
                    let (st, sn, sp) = match s {
                        Some(s) => {
                            let mpc = Mpc::new(*s).unwrap();
                            (
                                closed_loop(&mpc, &npm, &p, alpha, false, 80.0, &steps),
                                closed_loop(&mpc, &npm, &p, alpha, false, 80.0, &sine),
                                Some(closed_loop(&mpc, &npm, &p, alpha, true, 80.0, &sine)),
                            )
                        }
                        None => {
                            let pid = crate::pid::PidSettings::default();
                            (
                                closed_loop_pid(&pid, &npm, &p, 80.0, &steps),
                                closed_loop_pid(&pid, &npm, &p, 80.0, &sine),
                                None,
                            )
                        }
                    };
                    let pname = if s.is_none() {
                        &pname[..pname.find(',').unwrap_or(pname.len())]
                    } else {
                        pname
                    };
                    println!(
                        "| {name} | {pname} | {:.5} | {:.5} | {:.5} | {} |",
                        st.rms(),
                        rms_tails(&st, seg, tail),
                        sn.rms_from(from),
                        sp.map_or("-".into(), |r| format!("{:.5}", r.rms_from(from)))
                    );
                }
            }
        }
    }

    // ---- closed-loop tests (debug build: a few seconds) ----

    /// Final error and settling time (last sample outside +-5e-4) of each 10 s step segment.
    fn segments(run: &Run) -> Vec<(f64, f64)> {
        let seg = (STEP_S / 0.03).round() as usize;
        run.err
            .chunks(seg)
            .filter(|c| c.len() == seg)
            .map(|c| {
                let settle = c
                    .iter()
                    .rposition(|e| e.abs() > 5e-4)
                    .map_or(0.0, |k| (k + 1) as f64 * 0.03);
                (c[c.len() - 1], settle)
            })
            .collect()
    }

    #[test]
    fn thesis_settings_stall_in_si_units() {
        // Taken literally (SI units, mu0 = 10, J'J ~ 1e-4) the LM steps are ~1e-5 A: the
        // current never leaves u_min and the wire never heats.
        let mpc = Mpc::new(MpcSettings::thesis()).unwrap();
        let run = closed_loop(
            &mpc,
            &synthetic(),
            &ThermalParams::thesis(),
            0.0,
            false,
            20.0,
            &steps,
        );
        let umax = run.u.iter().cloned().fold(f64::MIN, f64::max);
        assert!(umax < 0.15 + 1e-3, "thesis preset moved to {umax}");
        assert!(run.rms() > 0.009, "rms {}", run.rms());
    }

    #[test]
    fn the_envelope_starts_at_the_present_output() {
        let d = |v: f64| UVec::repeat(v);
        // Contracting wire (dir -1): a first step that cools and loses strain is held at the
        // present output with no derivative, one that heats and loses strain is not.
        let mut env = Some((0.015, d(0.0), f64::NAN));
        let (y, dy) = monotone_envelope(&mut env, 0.011, d(3.0), -1.0, -1.0);
        assert_eq!((y, dy), (0.015, d(0.0)));
        let mut env = Some((0.015, d(0.0), f64::NAN));
        assert_eq!(
            monotone_envelope(&mut env, 0.011, d(3.0), 1.0, -1.0).0,
            0.011
        );
        // Off: the start changes nothing.
        let mut env = Some((0.015, d(0.0), f64::NAN));
        assert_eq!(
            monotone_envelope(&mut env, 0.011, d(3.0), -1.0, 0.0).0,
            0.011
        );
    }

    #[test]
    fn a_wipe_out_jump_on_the_first_predicted_step_is_held() {
        // A model whose loops do not close: the FOD curves from 90 C up start rising 25 K
        // later than the others, so cooling out of a minor loop (60 -> 80 -> 60.02 C) inside
        // the outer cooling branch from 110 C drops back onto that flatter branch (2e-3).
        let mut npm = synthetic();
        for (l, w) in npm.fod.levels.iter().zip(npm.fod.weights.iter_mut()) {
            if *l >= 90.0 {
                w[2] = 0.3 * 40.0;
                w[3] = 0.2 * 35.0;
            }
        }
        let mut mem = npm.init(30.0);
        for t in [110.0, 60.0, 80.0, 60.02] {
            npm.step(&mut mem, t);
        }
        let y_here = npm.step(&mut { mem }, 60.02);
        let y_out = npm.step(&mut { mem }, 59.5);
        assert!(y_out < y_here - 1e-3, "no jump: {y_here} -> {y_out}");
        let th = ThermalParams::thesis();
        let settings = MpcSettings {
            n1: 1,
            terminal_weight: 0.0,
            ..MpcSettings::default()
        };
        let x = MpcInput {
            t: 60.02,
            memory: &mem,
            u_prev: 0.15,
            r: th.resistance_ohm,
            bias: 0.0,
            setpoints: &[0.03],
            t_hold: f64::NAN,
        };
        // At the lowest current the wire cools from the first predicted step on.
        let u = UVec::repeat(0.15);
        let strain_rows = |monotone: bool| {
            let mpc = Mpc::new(MpcSettings {
                monotone,
                ..settings
            })
            .unwrap();
            let mut rows = [(0.0, UVec::zeros()); 16];
            mpc.residuals(&npm, &th, &x, &u, f64::NAN, &mut rows);
            rows[..settings.n2].to_vec()
        };
        let held = strain_rows(true);
        let r_here = (0.03 - y_here) / settings.y_scale;
        assert!(
            held.iter()
                .all(|(r, dr)| (r - r_here).abs() < 1e-9 && dr.norm() == 0.0),
            "{held:?}"
        );
        // Without the envelope the first step already shows the jump.
        assert!(strain_rows(false)[0].0 > r_here + 1.0);
    }

    #[test]
    fn monotone_envelope_holds_moves_against_the_direction() {
        let d = |v: f64| UVec::repeat(v);
        let mut env = None;
        // Contracting wire (dir -1), cooling (moved -1): strain may only rise.
        assert_eq!(
            monotone_envelope(&mut env, 0.010, d(1.0), -1.0, -1.0).0,
            0.010
        );
        assert_eq!(
            monotone_envelope(&mut env, 0.012, d(2.0), -1.0, -1.0).0,
            0.012
        );
        let (y, dy) = monotone_envelope(&mut env, 0.011, d(3.0), -1.0, -1.0);
        assert_eq!((y, dy), (0.012, d(2.0)), "a dip is held");
        assert_eq!(
            monotone_envelope(&mut env, 0.013, d(4.0), -1.0, -1.0).0,
            0.013
        );
        // A reversal (heating) restarts it; then falling is the allowed way.
        assert_eq!(
            monotone_envelope(&mut env, 0.009, d(5.0), 1.0, -1.0).0,
            0.009
        );
        assert_eq!(
            monotone_envelope(&mut env, 0.008, d(5.0), 1.0, -1.0).0,
            0.008
        );
        assert_eq!(
            monotone_envelope(&mut env, 0.0085, d(5.0), 1.0, -1.0).0,
            0.008
        );
        // Off (dir 0) or no temperature change: the model's value.
        assert_eq!(monotone_envelope(&mut env, 0.02, d(0.0), 1.0, 0.0).0, 0.02);
        assert_eq!(monotone_envelope(&mut env, 0.03, d(0.0), 0.0, -1.0).0, 0.03);
    }

    /// The synthetic model with a wrong-way bump on every FOD curve near 80 C: cooling from
    /// above it first lowers the strain (what identified curves do where the wire lagged).
    fn dipped() -> Npm {
        let mut npm = synthetic();
        for w in npm.fod.weights.iter_mut() {
            w[1] = -0.5;
            w[3] = 0.5 * 80.0;
            w[5] = -0.004;
        }
        npm
    }

    /// The costed predicted strains of a cooling prediction at `u_min` from 84 C.
    fn cooling_prediction(monotone: bool) -> Vec<f64> {
        let s = MpcSettings {
            n1: 1,
            n2: 60,
            nu: 1,
            u_min: 0.0,
            terminal_weight: 0.0,
            monotone,
            ..MpcSettings::default()
        };
        let mpc = Mpc::new(s).unwrap();
        let npm = dipped();
        let mut mem = npm.init(30.0);
        npm.step(&mut mem, 110.0);
        npm.step(&mut mem, 84.0);
        let sp = [0.02];
        let x = MpcInput {
            t: 84.0,
            memory: &mem,
            u_prev: 0.0,
            r: 2.0,
            bias: 0.0,
            setpoints: &sp,
            t_hold: f64::NAN,
        };
        let mut out = vec![(0.0, UVec::zeros()); mpc.n_residuals()];
        let n = mpc.residuals(
            &npm,
            &ThermalParams::thesis(),
            &x,
            &UVec::zeros(),
            0.0,
            &mut out,
        );
        out[..s.n2]
            .iter()
            .take(n)
            .map(|(r, _)| 0.02 - r * s.y_scale)
            .collect()
    }

    #[test]
    fn monotone_prediction_never_moves_against_the_wire() {
        assert_eq!(dipped().major_direction(), -1.0);
        let falls = |y: &[f64]| y.windows(2).any(|w| w[1] < w[0] - 1e-15);
        let raw = cooling_prediction(false);
        assert!(falls(&raw), "the dipped model must dip: {raw:?}");
        let held = cooling_prediction(true);
        assert!(!falls(&held), "{held:?}");
        // Past the dip the model's own (rising) values come back.
        assert_eq!(held.last(), raw.last());
    }

    #[test]
    fn default_tracks_steps_up_and_down_across_the_range() {
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        for k in [1.0, 2.0] {
            let run = closed_loop(
                &mpc,
                &steep(k),
                &ThermalParams::thesis(),
                0.0,
                false,
                80.0,
                &steps,
            );
            for (i, (end, settle)) in segments(&run).into_iter().enumerate() {
                assert!(
                    end.abs() < 1e-4,
                    "wire {k}, step {i} to {}: final error {end}",
                    STEPS[i]
                );
                assert!(
                    settle < 8.5,
                    "wire {k}, step {i} to {}: settles in {settle} s",
                    STEPS[i]
                );
            }
            assert!(run.u.iter().all(|u| (0.15..=0.5).contains(u)));
        }
    }

    #[test]
    fn default_is_offset_free_with_mismatched_thermal_model_and_bias() {
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let run = closed_loop(&mpc, &synthetic(), &mismatched(), 0.2, false, 80.0, &steps);
        for (i, (end, _)) in segments(&run).into_iter().enumerate() {
            assert!(
                end.abs() < 2e-4,
                "step {i} to {}: final error {end}",
                STEPS[i]
            );
        }
        // Without the bias the same loop keeps a steady-state error somewhere.
        let raw = closed_loop(&mpc, &synthetic(), &mismatched(), 0.0, false, 80.0, &steps);
        let worst = segments(&raw).iter().map(|s| s.0.abs()).fold(0.0, f64::max);
        assert!(worst > 1e-3, "no offset without bias? {worst}");
        // On the steep wire a 4 K temperature error spans the whole transformation and one
        // step limit-cycles (docs/mpc.md); the run as a whole still tracks.
        let steep_run = closed_loop(&mpc, &steep(2.0), &mismatched(), 0.2, false, 80.0, &steps);
        let seg = (STEP_S / 0.03).round() as usize;
        assert!(
            steep_run.rms_settled(seg) < 1e-3,
            "{}",
            steep_run.rms_settled(seg)
        );
    }

    #[test]
    fn default_tracks_a_sine_better_than_the_thesis_preset() {
        let from = (20.0 / 0.03) as usize;
        let d = Mpc::new(MpcSettings::default()).unwrap();
        let t = Mpc::new(MpcSettings::thesis()).unwrap();
        let npm = synthetic();
        let exact = ThermalParams::thesis();
        let rd = closed_loop(&d, &npm, &exact, 0.0, false, 60.0, &sine).rms_from(from);
        let rp = closed_loop(&d, &npm, &exact, 0.0, true, 60.0, &sine).rms_from(from);
        let rm = closed_loop(&d, &npm, &mismatched(), 0.2, false, 60.0, &sine).rms_from(from);
        let rt = closed_loop(&t, &npm, &exact, 0.0, false, 60.0, &sine).rms_from(from);
        assert!(
            rd < 1e-3 && rp < 1e-3 && rm < 1.5e-3,
            "default {rd} preview {rp} mismatched {rm}"
        );
        assert!(rt > 10.0 * rd, "thesis {rt} default {rd}");
    }

    // ---- solver properties ----

    #[test]
    fn invalid_inputs_return_u_min_with_a_fault_status() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mem = npm.init(40.0);
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let ok = MpcInput {
            t: 40.0,
            memory: &mem,
            u_prev: 0.2,
            r: 2.0,
            bias: 0.0,
            setpoints: &[0.02],
            t_hold: f64::NAN,
        };
        assert!(!mpc.solve(&npm, &th, &ok).status.is_fault());
        let nan = f64::NAN;
        let sp_nan = [nan];
        let cases = [
            MpcInput { t: nan, ..ok },
            MpcInput {
                t: f64::INFINITY,
                ..ok
            },
            MpcInput { u_prev: nan, ..ok },
            MpcInput { r: 0.0, ..ok },
            MpcInput { r: -1.0, ..ok },
            MpcInput { bias: nan, ..ok },
            MpcInput {
                setpoints: &[],
                t_hold: f64::NAN,
                ..ok
            },
            MpcInput {
                setpoints: &sp_nan,
                t_hold: f64::NAN,
                ..ok
            },
        ];
        for x in cases {
            let sol = mpc.solve(&npm, &th, &x);
            assert_eq!(sol.status, MpcStatus::InvalidInput, "{x:?}");
            assert_eq!(sol.u, 0.15);
            assert!(!sol.converged);
        }
        // A setpoint beyond the horizon is never used, so it may be anything.
        let mut long = [0.02; 40];
        long[39] = nan;
        let sol = mpc.solve(
            &npm,
            &th,
            &MpcInput {
                setpoints: &long,
                t_hold: f64::NAN,
                ..ok
            },
        );
        assert!(!sol.status.is_fault());
        // A resistance so large that the prediction overflows: a fault, not a panic.
        let sol = mpc.solve(&npm, &th, &MpcInput { r: 1e300, ..ok });
        assert!(sol.status.is_fault() && sol.u == 0.15, "{sol:?}");
    }

    #[test]
    fn settings_validate_and_roundtrip() {
        for s in [MpcSettings::thesis(), MpcSettings::default()] {
            s.validate().unwrap();
            let text = serde_json::to_string(&s).unwrap();
            assert_eq!(MpcSettings::from_json(&text).unwrap(), s);
        }
        let bad = [
            MpcSettings {
                nu: 0,
                ..MpcSettings::default()
            },
            MpcSettings {
                nu: NU_MAX + 1,
                ..MpcSettings::default()
            },
            MpcSettings {
                n1: 4,
                n2: 3,
                ..MpcSettings::default()
            },
            MpcSettings {
                mu_factor: 1.0,
                ..MpcSettings::default()
            },
            MpcSettings {
                u_min: 0.5,
                u_max: 0.5,
                ..MpcSettings::default()
            },
            MpcSettings {
                y_scale: 0.0,
                ..MpcSettings::default()
            },
            MpcSettings {
                block: 0,
                ..MpcSettings::default()
            },
            MpcSettings {
                lambda: f64::NAN,
                ..MpcSettings::default()
            },
            MpcSettings {
                hold_band: -1e-4,
                ..MpcSettings::default()
            },
            MpcSettings {
                hold_band: f64::INFINITY,
                ..MpcSettings::default()
            },
        ];
        for s in bad {
            assert!(Mpc::new(s).is_err(), "{s:?}");
        }
        let e = MpcSettings::from_json(r#"{"n1": 2, "bogus": 1}"#).unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let mut v: serde_json::Value = serde_json::to_value(MpcSettings::default()).unwrap();
        v["damping"] = "fancy".into();
        let e = MpcSettings::from_json(&v.to_string()).unwrap_err();
        assert!(e.to_string().contains("damping"), "{e}");
    }

    /// [`Mpc::feedforward`] at temperature `t` for the held target `y` (no bias).
    fn ff(mpc: &Mpc, npm: &Npm, th: &ThermalParams, mem: &Memory, t: f64, y: f64) -> (f64, f64) {
        let x = MpcInput {
            t,
            memory: mem,
            u_prev: 0.3,
            r: 2.0,
            bias: 0.0,
            setpoints: &[y],
            t_hold: f64::NAN,
        };
        mpc.feedforward(npm, th, &x)
    }

    #[test]
    fn feedforward_inverts_the_active_branch() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        // Heating from cold: the target is on the major ascending curve.
        let mut mem = npm.init(31.0);
        npm.step(&mut mem, 40.0);
        let (t, u) = ff(&mpc, &npm, &th, &mem, 40.0, 0.02);
        let mut m = mem;
        assert!((npm.step(&mut m, t) - 0.02).abs() <= 1e-8, "T* = {t}");
        assert!((th.steady_state(u, 2.0) - t).abs() < 1e-6);
        // Hot, asking for more strain: the inverse is on the cooling branch from the peak,
        // far colder than the heating branch would say (the hysteresis gap).
        let mut hot = npm.init(31.0);
        npm.step(&mut hot, 120.0);
        let (tc, _) = ff(&mpc, &npm, &th, &hot, 120.0, 0.02);
        assert!(tc < t - 10.0, "cooling inverse {tc} vs heating {t}");
        let mut m = hot;
        assert!((npm.step(&mut m, tc) - 0.02).abs() <= 1e-8);
        // Out of reach: the nearer end of the reachable range.
        let (tl, ul) = ff(&mpc, &npm, &th, &mem, 40.0, -1.0);
        assert!((tl - th.steady_state(0.5, 2.0)).abs() < 1e-9 && ul == 0.5);
    }

    #[test]
    fn the_inverse_is_the_nearest_root_on_the_way() {
        // Two roots (40 and 60) and both ends positive: a bracket of the ends sees none.
        let two = |t: f64| (t - 40.0) * (t - 60.0);
        let up = Mpc::invert(&two, (30.0, two(30.0)), 100.0).unwrap();
        let down = Mpc::invert(&two, (100.0, two(100.0)), 30.0).unwrap();
        assert!(
            (up - 40.0).abs() < 1e-3 && (down - 60.0).abs() < 1e-3,
            "{up} {down}"
        );
        // No root on the way: the far end, even where the model's output turns back.
        let none = |t: f64| (t - 52.0).powi(2) + 1.0;
        assert_eq!(Mpc::invert(&none, (30.0, none(30.0)), 100.0), Some(100.0));
        assert_eq!(Mpc::invert(&none, (30.0, none(30.0)), 30.0), Some(30.0));
        assert_eq!(Mpc::invert(&|_| f64::NAN, (30.0, f64::NAN), 100.0), None);
    }

    #[test]
    fn the_feedforward_of_bad_inputs_is_nan_not_a_panic() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let mem = npm.init(40.0);
        let nan = f64::NAN;
        for (t, r, sp) in [
            (40.0, nan, &[0.02][..]),
            (40.0, 0.0, &[0.02][..]),
            (40.0, -2.0, &[0.02][..]),
            (40.0, f64::INFINITY, &[0.02][..]),
            (nan, 2.0, &[0.02][..]),
            (40.0, 2.0, &[nan][..]),
            (40.0, 2.0, &[][..]),
        ] {
            let x = MpcInput {
                t,
                memory: &mem,
                u_prev: 0.3,
                r,
                bias: 0.0,
                setpoints: sp,
                t_hold: f64::NAN,
            };
            let (t_star, u_ff) = mpc.feedforward(&npm, &th, &x);
            assert!(
                t_star.is_nan() && u_ff.is_nan(),
                "{t} {r} {sp:?}: {t_star} {u_ff}"
            );
        }
    }

    #[test]
    fn the_feedforward_goes_the_way_the_wire_has_to() {
        // Hot on the major loop, then cooled into the dead band: asking for slightly less
        // strain must heat (the wire cannot lose strain by cooling), even where the model's
        // output one way or the other is flat.
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let mut mem = npm.init(31.0);
        npm.step(&mut mem, 75.0);
        let y_here = npm.step(&mut mem, 70.0);
        let (heat, _) = ff(&mpc, &npm, &th, &mem, 70.0, y_here - 1e-3);
        let (cool, _) = ff(&mpc, &npm, &th, &mem, 70.0, y_here + 1e-3);
        assert!(heat > 70.0 && cool < 70.0, "heat {heat} cool {cool}");
    }

    #[test]
    fn a_target_within_the_hold_band_holds_the_present_temperature() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let mut mem = npm.init(31.0);
        let y = npm.step(&mut mem, 70.0);
        let band = MpcSettings {
            hold_band: 2e-4,
            ..MpcSettings::default()
        };
        let mpc_band = Mpc::new(band).unwrap();
        let (t, u) = ff(&mpc_band, &npm, &th, &mem, 70.0, y + 1e-4);
        assert_eq!(t, 70.0);
        assert_eq!(u, th.steady_current(70.0, 2.0).clamp(0.15, 0.5));
        let (t0, _) = ff(&mpc, &npm, &th, &mem, 70.0, y + 1e-4);
        assert!(t0 < 70.0, "{t0}");
    }

    #[test]
    fn a_held_target_is_kept_while_the_model_meets_it_there() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mut mem = npm.init(31.0);
        let y = npm.step(&mut mem, 70.0);
        // The estimate has dithered 0.3 K up since the target 70 C was chosen.
        let y_here = npm.step(&mut mem, 70.3);
        let ff_hold = |band: f64, t_hold: f64, sp: f64| {
            let mpc = Mpc::new(MpcSettings {
                hold_band: band,
                ..MpcSettings::default()
            })
            .unwrap();
            let x = MpcInput {
                t: 70.3,
                memory: &mem,
                u_prev: 0.3,
                r: 2.0,
                bias: 0.0,
                setpoints: &[sp],
                t_hold,
            };
            mpc.feedforward(&npm, &th, &x).0
        };
        let sp = 0.5 * (y + y_here);
        assert!((y - sp).abs() < 2e-4 && (y_here - sp).abs() < 2e-4);
        // Kept: the last target still meets the setpoint, though the present temperature does.
        assert_eq!(ff_hold(2e-4, 70.0, sp), 70.0);
        // Without a last target, the present temperature (the band as before).
        assert_eq!(ff_hold(2e-4, f64::NAN, sp), 70.3);
        // A last target the model no longer meets is dropped.
        let off = sp + 3e-4;
        assert!((npm.step(&mut { mem }, 70.0) - off).abs() > 2e-4);
        assert_ne!(ff_hold(2e-4, 70.0, off), 70.0);
        // No band, no holding: the inverse.
        let t_inv = ff_hold(0.0, 70.0, sp);
        assert!(t_inv != 70.0 && t_inv != 70.3, "{t_inv}");
    }

    #[test]
    fn the_hold_band_applies_to_a_held_setpoint_only() {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let s = MpcSettings {
            hold_band: 2e-4,
            ..MpcSettings::default()
        };
        let mpc = Mpc::new(s).unwrap();
        let mut mem = npm.init(31.0);
        let y = npm.step(&mut mem, 70.0);
        let held = [y + 1e-4];
        let mut moving = [y + 1e-4; 8];
        moving[0] = y;
        for (sp, is_held) in [(&held[..], true), (&moving[..], false)] {
            let x = MpcInput {
                t: 70.0,
                memory: &mem,
                u_prev: 0.3,
                r: 2.0,
                bias: 0.0,
                setpoints: sp,
                t_hold: f64::NAN,
            };
            let sol = mpc.solve(&npm, &th, &x);
            assert_eq!(
                sol.t_target == 70.0,
                is_held,
                "{sp:?}: T* = {}",
                sol.t_target
            );
        }
    }

    fn settings_strategy() -> impl Strategy<Value = MpcSettings> {
        (
            (1usize..4, 0usize..20, 1usize..=NU_MAX, 1usize..6),
            (0.0f64..0.2, 1e-3f64..100.0, 2.0f64..20.0, 0usize..12),
            (0.0f64..0.3, 0.05f64..0.3, 0.01f64..0.1),
            (
                any::<bool>(),
                0usize..3,
                prop_oneof![Just(1.0), 1e-4f64..1e-2],
                0.0f64..1.0,
            ),
        )
            .prop_map(
                |(
                    (n1, extra, nu, block),
                    (lambda, mu0, mu_factor, q),
                    (u_min, span, ts),
                    (marq, init, ys, tw),
                )| {
                    MpcSettings {
                        n1,
                        n2: n1 + extra,
                        nu,
                        lambda,
                        mu0,
                        mu_factor,
                        max_iter: q,
                        tol: 0.0,
                        tol_step: 0.0,
                        u_min,
                        u_max: u_min + span,
                        ts,
                        damping: if marq {
                            Damping::Marquardt
                        } else {
                            Damping::Plain
                        },
                        y_scale: ys,
                        u_scale: if ys == 1.0 { 1.0 } else { span },
                        block,
                        init: [
                            InitialGuess::Hold,
                            InitialGuess::Feedforward,
                            InitialGuess::Best,
                        ][init],
                        terminal_weight: tw,
                        // Both ways, without another strategy in the tuple.
                        monotone: tw > 0.5,
                        hold_band: if tw > 0.5 { 1e-4 } else { 0.0 },
                    }
                },
            )
    }

    fn weird() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -50.0f64..250.0,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-1e300),
        ]
    }

    fn memory_for(npm: &Npm, hist: &[f64]) -> Memory {
        let mut m = npm.init(hist[0]);
        for t in hist {
            npm.step(&mut m, *t);
        }
        m
    }

    /// The memory's (branch, depth) after each predicted sample for control vector `u`.
    fn signature(
        mpc: &Mpc,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
    ) -> Vec<(Branch, usize)> {
        let s = mpc.settings();
        let mut m = *x.memory;
        let mut t = x.t;
        (1..=s.n2)
            .map(|j| {
                t = th.step(t, u[mpc.move_index(j - 1)], x.r, s.ts);
                npm.step(&mut m, t);
                (m.branch(), m.extrema().len())
            })
            .collect()
    }

    use crate::preisach::Branch;

    /// Residuals and Jacobian rows at `u` (terminal target 70 C).
    fn rows(
        mpc: &Mpc,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        n: usize,
    ) -> (Vec<f64>, Vec<UVec>) {
        let mut out = vec![(0.0, UVec::zeros()); n];
        assert_eq!(mpc.residuals(npm, th, x, u, 70.0, &mut out), n);
        out.into_iter().unzip()
    }

    #[test]
    fn jacobian_carries_a_reversal_inside_the_prediction() {
        // Heat for one block, cool for the next: the wire reverses at a temperature that
        // depends on U[0], and the cooling branch's anchor moves with it.
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mut mem = npm.init(31.0);
        npm.step(&mut mem, 84.0);
        let s = MpcSettings {
            n2: 12,
            nu: 2,
            block: 5,
            ..MpcSettings::default()
        };
        let mpc = Mpc::new(s).unwrap();
        let x = MpcInput {
            t: 84.0,
            memory: &mem,
            u_prev: 0.4,
            r: 2.0,
            bias: 0.0,
            setpoints: &[0.02],
            t_hold: f64::NAN,
        };
        let u = UVec::from([0.5, 0.15, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let sig = signature(&mpc, &npm, &th, &x, &u);
        assert_eq!(sig[0], (Branch::Heating, 0));
        assert_eq!(sig[11], (Branch::Cooling, 1), "{sig:?}");
        let n = mpc.n_residuals();
        let (_, jac) = rows(&mpc, &npm, &th, &x, &u, n);
        let h = 1e-7;
        let (mut up, mut um) = (u, u);
        up[0] += h;
        um[0] -= h;
        let (rp, _) = rows(&mpc, &npm, &th, &x, &up, n);
        let (rm, _) = rows(&mpc, &npm, &th, &x, &um, n);
        // Sample 12 (residual 10) is 6 samples after the reversal.
        let fd = (rp[10] - rm[10]) / (2.0 * h);
        assert!(
            (fd - jac[10][0]).abs() < 1e-5 * (1.0 + fd.abs()),
            "fd {fd} analytic {}",
            jac[10][0]
        );
        // Without the anchor's dependence the derivative would be far off.
        let slope_only = {
            let mut m = mem;
            let mut t = 84.0;
            let mut dt = 0.0;
            let mut d = 0.0;
            for j in 0..12 {
                let (nt, a, b) = th.step_partials(t, u[mpc.move_index(j)], 2.0, s.ts);
                dt = a * dt + if j < 5 { b } else { 0.0 };
                t = nt;
                d = -npm.step_slope(&mut m, t).1 * dt / s.y_scale;
            }
            d
        };
        assert!(
            (slope_only - fd).abs() > 0.1 * fd.abs(),
            "slope-only {slope_only} fd {fd}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn u_stays_within_bounds_and_solves_are_deterministic(
            s in settings_strategy(),
            hist in proptest::collection::vec(20.0f64..140.0, 1..20),
            t in weird(),
            u_prev in prop_oneof![-1.0f64..2.0, Just(f64::NAN)],
            r in prop_oneof![0.5f64..5.0, Just(0.0), Just(f64::NAN)],
            sp in proptest::collection::vec(prop_oneof![20 => -0.01f64..0.05, 1 => Just(f64::NAN)], 0..30),
            bias in -0.01f64..0.01,
        ) {
            let npm = synthetic();
            let th = ThermalParams::thesis();
            let mem = memory_for(&npm, &hist);
            let mpc = Mpc::new(s).unwrap();
            let x = MpcInput { t, memory: &mem, u_prev, r, bias, setpoints: &sp, t_hold: f64::NAN };
            let a = mpc.solve(&npm, &th, &x);
            let b = mpc.solve(&npm, &th, &x);
            prop_assert!(a.u >= s.u_min && a.u <= s.u_max, "{:?}", a);
            prop_assert!(a.u_vec.iter().all(|v| *v >= s.u_min && *v <= s.u_max));
            prop_assert!(a.iterations <= s.max_iter);
            prop_assert_eq!(a.u.to_bits(), b.u.to_bits());
            prop_assert_eq!(a.cost.to_bits(), b.cost.to_bits());
            prop_assert_eq!(a.u_vec.map(f64::to_bits), b.u_vec.map(f64::to_bits));
            prop_assert_eq!(a.status, b.status);
            if a.status.is_fault() {
                prop_assert_eq!(a.u, s.u_min);
            } else {
                prop_assert!(a.cost.is_finite() && a.cost >= 0.0);
            }
        }

        #[test]
        fn the_feedforward_goes_the_wires_way_or_holds_in_the_band(
            hist in proptest::collection::vec(20.0f64..140.0, 1..20),
            t in 20.0f64..140.0,
            y in -0.01f64..0.05,
            band in prop_oneof![Just(0.0), 1e-5f64..3e-3],
        ) {
            let npm = synthetic();
            let th = ThermalParams::thesis();
            let mem = memory_for(&npm, &hist);
            let mpc = Mpc::new(MpcSettings { hold_band: band, ..MpcSettings::default() }).unwrap();
            let x = MpcInput { t, memory: &mem, u_prev: 0.3, r: 2.0, bias: 0.0, setpoints: &[y], t_hold: f64::NAN };
            let (t_star, u_ff) = mpc.feedforward(&npm, &th, &x);
            let mut m = mem;
            let miss = npm.step(&mut m, t) - y;
            let (cold, hot) = (th.steady_state(0.15, 2.0), th.steady_state(0.5, 2.0));
            let here = t.clamp(cold, hot);
            prop_assert!((0.15..=0.5).contains(&u_ff), "u_ff {}", u_ff);
            if miss.abs() <= band {
                prop_assert_eq!(t_star, t);
            } else if miss > 0.0 {
                // Too much strain: this wire loses it by heating, never by cooling.
                prop_assert!(here <= t_star && t_star <= hot, "{} {} {}", t, t_star, miss);
            } else {
                prop_assert!(cold <= t_star && t_star <= here, "{} {} {}", t, t_star, miss);
            }
            // Stopped inside the range: the output crosses the target there (a root, or a
            // wipe-out jump across it, where the search ends within its 1e-4 C bracket).
            let f = |temp: f64| {
                let mut m = mem;
                npm.step(&mut m, temp) - y
            };
            if miss.abs() > band && t_star != here && t_star != hot && t_star != cold {
                let crosses = (f(t_star - 2e-4) > 0.0) != (f(t_star + 2e-4) > 0.0);
                prop_assert!(f(t_star).abs() < 1e-6 || crosses, "{} at {}", f(t_star), t_star);
            }
        }

        #[test]
        fn lm_never_accepts_a_worse_cost_and_ends_no_worse_than_it_started(
            s in settings_strategy(),
            hist in proptest::collection::vec(20.0f64..140.0, 1..20),
            t in 20.0f64..140.0,
            u_prev in 0.0f64..0.6,
            sp in -0.005f64..0.045,
            bias in -0.005f64..0.005,
        ) {
            let npm = synthetic();
            let th = ThermalParams::thesis();
            let mem = memory_for(&npm, &hist);
            let mpc = Mpc::new(s).unwrap();
            let sps = [sp];
            let x = MpcInput { t, memory: &mem, u_prev, r: 2.0, bias, setpoints: &sps, t_hold: f64::NAN };
            let mut costs = Vec::new();
            let sol = mpc.solve_observed(&npm, &th, &x, |it| costs.push(*it));
            let mut current = f64::INFINITY;
            for it in &costs {
                prop_assert!(it.cost <= current, "cost rose: {:?}", costs);
                if it.accepted {
                    prop_assert!(it.trial_cost < it.cost);
                }
                current = it.cost;
            }
            if let (Some(first), false) = (costs.first(), sol.status.is_fault()) {
                prop_assert!(sol.cost <= first.cost);
            }
            // The reported cost is the cost of the reported vector.
            let t_term = if sol.t_target.is_finite() { sol.t_target } else { t };
            prop_assert_eq!(mpc.cost(&npm, &th, &x, &sol.u_vec, t_term).to_bits(), sol.cost.to_bits());
        }

        #[test]
        fn jacobian_matches_finite_differences_away_from_reversals(
            s in settings_strategy(),
            hist in proptest::collection::vec(20.0f64..140.0, 1..20),
            t in 25.0f64..135.0,
            u in proptest::array::uniform8(0.05f64..0.6),
            sp in proptest::collection::vec(-0.005f64..0.045, 1..10),
        ) {
            let npm = synthetic();
            let th = ThermalParams::thesis();
            let mem = memory_for(&npm, &hist);
            let mpc = Mpc::new(s).unwrap();
            let x = MpcInput { t, memory: &mem, u_prev: 0.3, r: 2.0, bias: 0.001, setpoints: &sp, t_hold: f64::NAN };
            let u = UVec::from(u);
            let n = mpc.n_residuals();
            let (r0, jac) = rows(&mpc, &npm, &th, &x, &u, n);
            let sig = signature(&mpc, &npm, &th, &x, &u);
            let h = 1e-7;
            for i in 0..s.nu {
                let (mut up, mut um) = (u, u);
                up[i] += h;
                um[i] -= h;
                // A reversal or wipe-out moving between the perturbed runs is a kink: skip.
                if signature(&mpc, &npm, &th, &x, &up) != sig || signature(&mpc, &npm, &th, &x, &um) != sig {
                    continue;
                }
                let (rp, _) = rows(&mpc, &npm, &th, &x, &up, n);
                let (rm, _) = rows(&mpc, &npm, &th, &x, &um, n);
                for k in 0..n {
                    let fd = (rp[k] - rm[k]) / (2.0 * h);
                    let an = jac[k][i];
                    prop_assert!(
                        (fd - an).abs() <= 1e-5 * (1.0 + an.abs()) + 1e-7 * r0[k].abs(),
                        "residual {} column {}: fd {} analytic {}", k, i, fd, an
                    );
                }
            }
            // Columns beyond nu are zero.
            for row in &jac {
                for i in s.nu..NU_MAX {
                    prop_assert_eq!(row[i], 0.0);
                }
            }
        }
    }
}
