//! One actuator's whole control step, and the batch step over many actuators.
//!
//! Per sample `k`, with the strain `y(k)` just measured (after `u(k-1)` was applied for one
//! period):
//! 1. temperature estimate `T(k) = step(T(k-1), u(k-1), R)` (2.38), `R` from V/I when measured,
//!    the step shrunk by the latent heat of what the model says transforms on the way when the
//!    thermal parameters have one ([`ThermalParams::latent_factor`]); then the strain-driven
//!    temperature correction and the on-line convection multiplier (see the settings);
//!    A reading that is [`StepInput::latency_s`] old (a camera's frame) is advanced to `k` by
//!    the model's predicted change since it was taken (see `advanced`), when
//!    [`ControllerSettings::latency_compensation`] is on;
//! 2. the NPM steps its memory to `T(k)` and predicts `y_p(k)` (the one-step-ahead prediction);
//! 3. the ANPM (EKF) adapts the active curves to `y(k)` (when adaptation is on and the sample is
//!    valid); a diverged model falls back to the offline NPM (SPEC section 7);
//! 4. an output correction `bias` (offset-free control) is filtered from `y(k) - y_model(k)`;
//! 5. the MPC (or the PID, or the open-loop current) chooses `u(k)`, clamped to the limits;
//! 6. safety: an invalid sample (non-finite, out of range, stale: the caller says), an
//!    estimated temperature above the limit or a failed solve put this actuator at zero current
//!    with a fault code; the thermal estimate keeps running so recovery is seamless.
//!
//! Deterministic, allocation-free and panic-free per step; the whole state is serde, so a
//! controller can be snapshotted and restored bit for bit.

use crate::correction::{CorrectionMode, CorrectionSettings, LostTest, Trend};
use crate::ekf::{Anpm, EkfReport, EkfSettings, EkfStatus};
use crate::error::Error;
use crate::model::ModelFile;
use crate::mpc::{Mpc, MpcInput, MpcSettings};
use crate::pid::{Pid, PidGains, PidSettings};
use crate::preisach::{Memory, Npm};
use crate::thermal::{InputKind, ThermalParams};
use serde::{Deserialize, Serialize};

/// How the current is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// ANPM + LM MPC.
    Mpc,
    /// The PID baseline.
    Pid,
    /// The current given in [`StepInput::open_loop_a`] (identification, experiments, manual).
    OpenLoop,
}

impl Mode {
    /// `"mpc"`, `"pid"` or `"open-loop"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Mpc => "mpc",
            Mode::Pid => "pid",
            Mode::OpenLoop => "open-loop",
        }
    }

    /// Parses `"mpc"`, `"pid"` or `"open-loop"`.
    pub fn parse(s: &str) -> Result<Self, Error> {
        match s {
            "mpc" => Ok(Mode::Mpc),
            "pid" => Ok(Mode::Pid),
            "open-loop" => Ok(Mode::OpenLoop),
            _ => Err(Error::InvalidInput(format!(
                "mode must be one of mpc, pid, open-loop; got {s:?}"
            ))),
        }
    }
}

/// Why an actuator is in its safe state (zero current). Codes are stable (logged).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// Normal operation.
    None,
    /// The strain sample is non-finite, outside the valid range, or stale.
    SensorInvalid,
    /// The estimated temperature is above the limit.
    OverTemperature,
    /// The MPC could not solve (invalid state or non-finite prediction).
    SolveFailed,
    /// The setpoint or open-loop current is non-finite.
    InvalidCommand,
}

impl Fault {
    /// Stable `snake_case` code.
    pub fn as_str(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::SensorInvalid => "sensor_invalid",
            Fault::OverTemperature => "over_temperature",
            Fault::SolveFailed => "solve_failed",
            Fault::InvalidCommand => "invalid_command",
        }
    }
}

/// Limits and options of one actuator's controller; the MPC, EKF and PID settings inside.
/// Missing keys take the preset's values; unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSettings {
    /// Lowest current while controlling, A (the safe state is 0 A, below it).
    pub u_min_a: f64,
    /// Highest current, A.
    pub u_max_a: f64,
    /// Control period, s.
    pub ts: f64,
    /// Estimated temperature above which the current is cut, C.
    pub temperature_limit_c: f64,
    /// Temperature the cut is released at again (hysteresis), C.
    pub temperature_resume_c: f64,
    /// A measured strain outside `[strain_valid_min, strain_valid_max]` is a sensor fault.
    pub strain_valid_min: f64,
    /// See `strain_valid_min`.
    pub strain_valid_max: f64,
    /// Adapt the NPM on line (ANPM); false: the offline NPM only.
    pub adapt: bool,
    /// Gain of the output-correction filter per sample (0: no correction, 1: last error).
    pub bias_gain: f64,
    /// Largest |bias|, strain.
    pub bias_max: f64,
    /// Gain of the temperature correction per sample (0: off). Where the active branch has a
    /// slope, the strain error says how far the thermal estimate is off (cooling-rate changes,
    /// model error): `dT = gain * e * s / (s^2 + s0^2)`, `s = dy/dT`.
    pub temperature_gain: f64,
    /// Slope below which the correction fades out (`s0`), strain/K.
    pub temperature_slope_min: f64,
    /// Largest correction per sample, K.
    pub temperature_step_max_c: f64,
    /// Gain of the temperature correction while the setpoint is held over the MPC's horizon
    /// (missing or null: `temperature_gain`). A hold sits still on a slope, where each sample's
    /// noise moves the estimate by up to `gain * noise / (2 s0)`; a strong gain there dithers
    /// the estimate and the held wire cycles thermally, while a moving reference needs it to
    /// follow cooling changes on fast wires.
    #[serde(default)]
    pub temperature_gain_held: Option<f64>,
    /// Gain of the on-line convection multiplier per kelvin of temperature correction (0:
    /// off). A correction that keeps pulling the estimate one way says the heat balance is
    /// off (the tube removed, a draught, a thinner wire): the multiplier on `h0` and `h2`
    /// moves by `-gain * dT` per sample, so the thermal model itself learns the cooling and
    /// stays right where the branch is flat and the strain says nothing. Missing in JSON: 0.
    #[serde(default)]
    pub convection_gain: f64,
    /// Range of the convection multiplier (`[1/r, r]`, r >= 1).
    #[serde(default = "default_convection_range")]
    pub convection_range: f64,
    /// Time constant of the low-pass the corrections go through before they move the
    /// multiplier, s (0: none): the corrections change sign within a cycle of the reference
    /// (heating and cooling branches), only their mean says the cooling changed.
    #[serde(default)]
    pub convection_tau_s: f64,
    /// The output correction and the lost-model test ([`crate::correction`]). Missing in
    /// JSON: the defaults (the `bias` filter, as before the setting).
    #[serde(default)]
    pub correction: CorrectionSettings,
    /// Compensate a reading's latency ([`StepInput::latency_s`]: a camera's frame is older
    /// than the period it is used in): the reading is advanced by the model's predicted
    /// change over the delay (a Smith predictor, see [`Controller::step`]). False: the reading
    /// is taken as the strain now. Missing in JSON: true (no latency given: no effect).
    #[serde(default = "yes")]
    pub latency_compensation: bool,
    /// LM MPC settings (`u_min`, `u_max` and `ts` are taken from the fields above).
    pub mpc: MpcSettings,
    /// Iterated EKF settings.
    pub ekf: EkfSettings,
    /// PID settings (limits and period taken from the fields above).
    pub pid: PidSettings,
}

impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            u_min_a: 0.15,
            u_max_a: 0.5,
            ts: 0.03,
            temperature_limit_c: 140.0,
            temperature_resume_c: 120.0,
            strain_valid_min: -0.02,
            strain_valid_max: 0.12,
            adapt: true,
            bias_gain: 0.05,
            bias_max: 0.01,
            // 0.2 per sample, up to 2 K: on a thin wire (0.1-0.14 mm, m c_p / (h A) near
            // 1.5-3 s) the cooling fluctuations under the disturbed sine move the wire's
            // temperature faster than 0.02 (up to 0.5 K) could follow, and the PID was ahead
            // there (3 of 128 random-wire cases). At held setpoints 0.02: at 0.2 a settled
            // hold on `flexinol_90c` turned into a thermal cycle (83-96 C, 0.15-0.5 A) where
            // it had been still to 0.01 K (docs/mpc.md).
            temperature_gain: 0.2,
            temperature_slope_min: 2e-4,
            temperature_step_max_c: 2.0,
            temperature_gain_held: Some(0.02),
            // 0.01/K: every closed-loop experiment on the four simulated wires has the ANPMPC
            // ahead of the PID (tests/test_experiments.py); at 0.005 the thin wire's disturbed
            // sine is not (0.00157 against 0.00144), at 0.05 the 0.1 Hz sines lose 30 %.
            convection_gain: 0.01,
            convection_range: 2.0,
            convection_tau_s: 1.0,
            correction: CorrectionSettings::default(),
            latency_compensation: true,
            // On the simulated Flexinol wire (docs/mpc.md, "closed loop on the plant") the
            // terminal temperature term at 1.0/K gave steps RMS 0.0046 and 0.05 Hz sine RMS
            // 0.00057 against 0.0141 / 0.0116 at the MPC's own default of 0.2/K: the identified
            // curves rise slightly before the transformation, so with a weak terminal term the
            // strain gradient pulls the current the wrong way on the flat parts.
            // The hold band at 2e-4 strain (half the camera's noise): a held step's current sat
            // at one of its bounds for 60 % of the holds on `flexinol_90c` without it, 14 %
            // with it (22-48 % and 10-25 % on the other three wires), the steps' slew 0.99 ->
            // 0.22 A/s, for steps RMS x1.03 (`benches/closed_loop_wires.py`, docs/mpc.md).
            mpc: MpcSettings {
                terminal_weight: 1.0,
                hold_band: 2e-4,
                ..MpcSettings::default()
            },
            // A tight band on how far the EKF may bend a curve from the offline one (0.003
            // strain instead of 0.03) with the temperature correction at 0.02: steps /
            // 0.05 Hz / 0.1 Hz / disturbed RMS 0.0047 / 0.00073 / 0.00155 / 0.0094, against
            // 0.0105 / 0.00094 / 0.0033 / 0.0152 without either (same wire, same model).
            // Wider bands let the EKF bend a curve into a local shape the feedforward then
            // inverts at the wrong temperature.
            ekf: EkfSettings {
                max_curve_dev: Some(0.003),
                max_wrong_way: Some(WRONG_WAY_STRAIN),
                ..EkfSettings::default()
            },
            pid: PidSettings::default(),
        }
    }
}

fn default_convection_range() -> f64 {
    2.0
}

fn yes() -> bool {
    true
}

impl ControllerSettings {
    /// The thesis's settings (section 2.9): its MPC and EKF presets, no output correction.
    pub fn thesis() -> Self {
        Self {
            bias_gain: 0.0,
            temperature_gain: 0.0,
            temperature_gain_held: None,
            convection_gain: 0.0,
            mpc: MpcSettings::thesis(),
            ekf: EkfSettings::thesis(),
            ..Self::default()
        }
    }

    /// A named preset: `"default"` or `"thesis"`.
    pub fn preset(name: &str) -> Result<Self, Error> {
        match name {
            "default" => Ok(Self::default()),
            "thesis" => Ok(Self::thesis()),
            _ => Err(Error::InvalidInput(format!(
                "controller preset must be \"default\" or \"thesis\", got {name:?}"
            ))),
        }
    }

    /// Parses JSON over a preset: missing keys keep the preset's values at every level.
    pub fn from_json_over(preset: &Self, text: &str) -> Result<Self, Error> {
        let base = serde_json::to_value(preset)
            .map_err(|e| Error::InvalidInput(format!("controller settings: {e}")))?;
        let patch: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::InvalidInput(format!("controller settings: {e}")))?;
        let merged = merge(base, patch);
        let s: Self = serde_path_to_error::deserialize(merged).map_err(|e| {
            let path = e.path().to_string();
            Error::InvalidInput(format!("controller.{path}: {}", e.into_inner()))
        })?;
        s.validated()
    }

    /// Copies the limits and period into the MPC and PID settings, and validates everything.
    pub fn validated(mut self) -> Result<Self, Error> {
        let fields = [
            ("u_min_a", self.u_min_a),
            ("u_max_a", self.u_max_a),
            ("ts", self.ts),
            ("temperature_limit_c", self.temperature_limit_c),
            ("temperature_resume_c", self.temperature_resume_c),
            ("strain_valid_min", self.strain_valid_min),
            ("strain_valid_max", self.strain_valid_max),
            ("bias_gain", self.bias_gain),
            ("bias_max", self.bias_max),
            ("temperature_gain", self.temperature_gain),
            ("temperature_slope_min", self.temperature_slope_min),
            ("temperature_step_max_c", self.temperature_step_max_c),
            ("convection_gain", self.convection_gain),
            ("convection_range", self.convection_range),
            ("convection_tau_s", self.convection_tau_s),
        ];
        for (name, v) in fields {
            crate::error::finite(&format!("controller.{name}"), v)?;
        }
        if !(0.0 <= self.u_min_a && self.u_min_a < self.u_max_a) {
            return Err(Error::InvalidInput(format!(
                "controller: need 0 <= u_min_a < u_max_a, got u_min_a = {}, u_max_a = {}",
                self.u_min_a, self.u_max_a
            )));
        }
        if self.ts <= 0.0 {
            return Err(Error::InvalidInput(format!(
                "controller.ts must be > 0, got {}",
                self.ts
            )));
        }
        if self.temperature_resume_c >= self.temperature_limit_c {
            return Err(Error::InvalidInput(format!(
                "controller: temperature_resume_c ({}) must be below temperature_limit_c ({})",
                self.temperature_resume_c, self.temperature_limit_c
            )));
        }
        if self.strain_valid_min >= self.strain_valid_max {
            return Err(Error::InvalidInput(format!(
                "controller: strain_valid_min ({}) must be below strain_valid_max ({})",
                self.strain_valid_min, self.strain_valid_max
            )));
        }
        if !(0.0..=1.0).contains(&self.bias_gain) || self.bias_max < 0.0 {
            return Err(Error::InvalidInput(format!(
                "controller: need 0 <= bias_gain <= 1 and bias_max >= 0, got {} and {}",
                self.bias_gain, self.bias_max
            )));
        }
        let held_ok = self
            .temperature_gain_held
            .is_none_or(|g| g.is_finite() && g >= 0.0);
        if self.temperature_gain < 0.0
            || !held_ok
            || self.temperature_slope_min <= 0.0
            || self.temperature_step_max_c < 0.0
        {
            return Err(Error::InvalidInput(format!(
                "controller: need temperature_gain >= 0, temperature_gain_held >= 0 (or \
                 null), temperature_slope_min > 0 and temperature_step_max_c >= 0, got {}, \
                 {:?}, {} and {}",
                self.temperature_gain,
                self.temperature_gain_held,
                self.temperature_slope_min,
                self.temperature_step_max_c
            )));
        }
        if self.convection_gain < 0.0 || self.convection_range < 1.0 || self.convection_tau_s < 0.0
        {
            return Err(Error::InvalidInput(format!(
                "controller: need convection_gain >= 0, convection_range >= 1 and \
                 convection_tau_s >= 0, got {}, {} and {}",
                self.convection_gain, self.convection_range, self.convection_tau_s
            )));
        }
        self.mpc.u_min = self.u_min_a;
        self.mpc.u_max = self.u_max_a;
        self.mpc.ts = self.ts;
        self.pid.u_min = self.u_min_a;
        self.pid.u_max = self.u_max_a;
        self.pid.ts = self.ts;
        self.mpc.validate()?;
        self.ekf.validate()?;
        self.correction.validate()?;
        self.pid.validate()?;
        Ok(self)
    }
}

/// Recursive JSON merge: objects merge key by key, anything else is replaced.
fn merge(base: serde_json::Value, patch: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match (base, patch) {
        (Value::Object(mut b), Value::Object(p)) => {
            for (k, v) in p {
                let merged = match b.remove(&k) {
                    Some(old) => merge(old, v),
                    None => v,
                };
                b.insert(k, merged);
            }
            Value::Object(b)
        }
        (_, p) => p,
    }
}

/// How far (strain) the EKF may turn a branch against the wire's direction
/// ([`EkfSettings::max_wrong_way`]) in the default settings: not at all. A tolerance lets the
/// wrongness grow by that much at every new reversal (the estimate dithering in a dead band
/// makes many): on a simulated wire whose EKF had turned a cooling branch the wrong way (0.05
/// Hz sine RMS 0.0030, the PID 0.0025), 0 gave 0.00054, 1e-4 and 5e-4 still 0.0030; on the four
/// presets x 3 seeds 0 and 1e-4 are within 1 % of each other (docs/mpc.md).
pub const WRONG_WAY_STRAIN: f64 = 0.0;

/// Longest setpoint preview a step takes; the MPC holds the last value beyond it.
pub const PREVIEW_MAX: usize = 32;

/// The future setpoints `r(k+1), r(k+2), ...`: the reference `yd(k+j)` of (2.37) when it is
/// known ahead (a trajectory), in a fixed array so that a step never allocates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preview {
    values: [f64; PREVIEW_MAX],
    len: usize,
}

impl Preview {
    /// No preview: the MPC holds the current setpoint over its horizon.
    pub const NONE: Self = Self {
        values: [0.0; PREVIEW_MAX],
        len: 0,
    };

    /// The first [`PREVIEW_MAX`] values of `v`, cut at the first non-finite one (a reference
    /// that ends, or a bad value, leaves the MPC holding the last good setpoint).
    pub fn from_slice(v: &[f64]) -> Self {
        let mut p = Self::NONE;
        for (dst, &x) in p.values.iter_mut().zip(v) {
            if !x.is_finite() {
                break;
            }
            *dst = x;
            p.len += 1;
        }
        p
    }

    /// The setpoints, `r(k+1)` first.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }
}

impl Default for Preview {
    fn default() -> Self {
        Self::NONE
    }
}

/// One sample in.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInput {
    /// Measured strain y(k).
    pub strain: f64,
    /// Strain setpoint (MPC and PID).
    pub setpoint: f64,
    /// Future setpoints for the MPC (the PID uses `setpoint` only).
    #[serde(default)]
    pub preview: Preview,
    /// Measured resistance V/I, ohms (NaN: use the model's).
    pub resistance_ohm: f64,
    /// False if the caller found the sample stale or the DAQ failed.
    pub valid: bool,
    /// The current to apply in open-loop mode, A.
    pub open_loop_a: f64,
    /// How old the strain reading is when it is used, s: its capture time to this step (a
    /// camera's frame), NaN where not known (every other sensor). Compensated when
    /// [`ControllerSettings::latency_compensation`] is on, up to [`LATENCY_MAX_PERIODS`]
    /// periods; NaN, zero or negative: the reading is the strain now.
    #[serde(default = "nan")]
    pub latency_s: f64,
}

/// The longest latency [`Controller::step`] compensates, in periods (a longer one is taken as
/// this many).
pub const LATENCY_MAX_PERIODS: usize = 8;

/// The adapted model's hysteresis memory and temperature at the last periods (the newest
/// first), kept once a step was given a latency: what a delayed reading saw is predicted from
/// them with the model in force now.
type Past = std::collections::VecDeque<(f64, Memory)>;

fn empty_past() -> Past {
    Past::with_capacity(LATENCY_MAX_PERIODS)
}

crate::record::step_output! {
    /// One sample out: the command and everything the logs need (the record's fields the step
    /// computes; see [`crate::record`]).
    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    pub struct StepOutput {
        /// The command to apply (0 in the safe state), in the input's unit: the current (A)
        /// for the current input, else a voltage (V), a PWM duty (0..1) or a power (W).
        command_a: f64 = 0.0 => Number, "A", false, Control, true;
        /// Electrical power the command delivers into the step's resistance by the model's
        /// drive, W (NaN for the current input, whose logs keep their fields).
        power_w: f64 = f64::NAN => Number, "W", true, Control, false;
        /// The model's prediction of y(k) before adapting to it (one step ahead).
        strain_pred: f64 = f64::NAN => Number, "", true, State, true;
        /// EKF prior innovation, measured - predicted strain (NaN when not updated).
        ekf_innovation: f64 = f64::NAN => Number, "", true, Control, true;
        /// Estimated wire temperature T(k) (thermal model (2.18)).
        temperature_c: f64 = f64::NAN => Number, "C", true, State, true;
        /// The offline NPM's prediction of y(k) (open loop, never adapted).
        strain_pred_offline: f64 = f64::NAN => Number, "", true, State, true;
        /// Output correction in force (offset-free control), strain.
        bias: f64 = 0.0 => Number, "", false, Control, true;
        /// Trace of the EKF covariance P.
        ekf_p_trace: f64 = f64::NAN => Number, "", true, Control, true;
        /// MPC cost (2.37) at the solution (NaN outside MPC mode).
        mpc_cost: f64 = f64::NAN => Number, "", true, Control, true;
        /// LM iterations of the MPC (0 outside MPC mode).
        mpc_iterations: u32 = 0 => Integer, "", false, Control, true;
        /// EKF outcome: 0 updated, 1 skipped, 2 rejected, 3 adaptation off.
        ekf_status: u8 = 3 => Integer, "", false, Control, true;
        /// The on-line convection multiplier on h0, h2 in force (1: the model's own).
        convection_scale: f64 = 1.0 => Number, "", false, Control, false;
        /// True on the step the adapted model was found diverged and reset to the offline one.
        model_reset: bool = false => Boolean, "", false, Unlogged, false;
        /// True when that reset was the lost-model test's (its one-step error against the
        /// open-loop model's, [`CorrectionSettings::lost_window`]), not the EKF's own.
        model_lost: bool = false => Boolean, "", false, Unlogged, false;
        /// The one-step prediction of y(k) with the output correction (what the MPC's
        /// prediction is one step ahead), made before y(k) was measured.
        strain_pred_corrected: f64 = f64::NAN => Number, "", true, Unlogged, false;
        /// Why the actuator is in its safe state (the loop refines the code it logs; missing
        /// in identification logs, which have no controller).
        fault: Fault = Fault::None => String, "", true, State, false;
    }
}

impl From<Fault> for crate::record::Value {
    fn from(f: Fault) -> Self {
        crate::record::Value::Str(f.as_str())
    }
}

/// One actuator's controller: thermal estimate, ANPM (with the offline NPM beside it), MPC, PID.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "ControllerState", into = "ControllerState")]
pub struct Controller {
    state: ControllerState,
    mpc: Mpc,
    /// The offline model's [`crate::preisach::Npm::major_direction`] (derived, not state).
    direction: f64,
}

/// Everything a controller remembers (the MPC is stateless and rebuilt from the settings).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerState {
    settings: ControllerSettings,
    thermal: ThermalParams,
    anpm: Anpm,
    pid: Pid,
    mode: Mode,
    memory: Memory,
    memory_offline: Memory,
    t_est: f64,
    u_prev: f64,
    bias: f64,
    /// On-line convection multiplier (see `ControllerSettings::convection_gain`).
    #[serde(default = "one")]
    h_scale: f64,
    /// Low-passed temperature correction, K per sample.
    #[serde(default)]
    correction_mean: f64,
    /// The trend filter of the output correction ([`crate::correction::Trend`]); it runs when
    /// it is the correction or the lost-model test is on (its noise estimate serves the test).
    #[serde(default = "fresh_trend")]
    trend: Trend,
    /// The lost-model test's statistics.
    #[serde(default)]
    lost: LostTest,
    /// The MPC's last terminal target while the setpoint was held (NaN: none), C.
    #[serde(default = "nan", with = "nan_as_null")]
    t_hold: f64,
    #[serde(with = "nan_as_null")]
    last_setpoint: f64,
    #[serde(with = "nan_as_null")]
    last_strain: f64,
    over_temperature: bool,
    steps: u64,
    /// A cap on the command below `u_max_a` (NaN: none), A: the output ramp after a latched
    /// fault is cleared, set by the caller each period (see [`Controller::set_current_cap`]).
    #[serde(default = "nan", with = "nan_as_null")]
    current_cap_a: f64,
    /// The last periods' (temperature, memory), for the latency compensation (empty until a
    /// step is given a latency; not written then, so such snapshots are as before).
    #[serde(default = "empty_past", skip_serializing_if = "Past::is_empty")]
    past: Past,
}

fn one() -> f64 {
    1.0
}

fn fresh_trend() -> Trend {
    Trend::new(&CorrectionSettings::default())
}

fn nan() -> f64 {
    f64::NAN
}

/// A float whose NaN means "none": JSON has no NaN and serde_json writes it as `null`, which
/// reads back as NaN here (a snapshot taken before the first setpoint, or while no target is
/// held, restores).
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_f64(*v)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

impl ControllerState {
    /// What `Controller::new` guarantees, checked again for a state restored from a snapshot
    /// (text from outside): settings that pass their own validation, the PID's and the EKF's
    /// settings the controller's, physical thermal parameters, a finite estimate and command
    /// within the limits. A snapshot breaking any of them is refused: its first step would
    /// panic in `f64::clamp` or command outside the limits (found by tests/fuzz_props.rs).
    fn check(&self) -> Result<(), Error> {
        let s = &self.settings;
        let refused = |what: &str| Error::Model(format!("controller snapshot: {what}"));
        if s.validated()? != *s {
            return Err(refused("settings disagree with their own validation"));
        }
        if self.pid.settings() != &s.pid || self.anpm.settings() != &s.ekf {
            return Err(refused(
                "the PID's or the EKF's settings are not the controller's",
            ));
        }
        self.thermal.validate().map_err(Error::Model)?;
        if self.thermal.input.kind == InputKind::Pwm && s.u_max_a > 1.0 {
            return Err(Error::InvalidInput(format!(
                "controller: a pwm input's u_max_a is a duty, at most 1, got {}",
                s.u_max_a
            )));
        }
        let r = s.convection_range;
        let ok = self.t_est.is_finite()
            && (0.0..=s.u_max_a).contains(&self.u_prev)
            && self.bias.abs() <= s.bias_max
            && (1.0 / r..=r).contains(&self.h_scale)
            && self.correction_mean.is_finite()
            && self.trend.is_valid()
            && (self.current_cap_a.is_nan() || (0.0..=f64::MAX).contains(&self.current_cap_a))
            && self.past.len() <= LATENCY_MAX_PERIODS
            && self.past.iter().all(|(t, _)| t.is_finite());
        if !ok {
            return Err(refused(
                "t_est, u_prev, bias, h_scale, correction_mean, trend or current_cap_a out of \
                 range (or too long a latency history)",
            ));
        }
        Ok(())
    }
}

impl From<Controller> for ControllerState {
    fn from(c: Controller) -> Self {
        c.state
    }
}

impl TryFrom<ControllerState> for Controller {
    type Error = Error;
    fn try_from(mut state: ControllerState) -> Result<Self, Error> {
        state.check()?;
        // Restored with just its length: room for the whole history, so no step allocates.
        state
            .past
            .reserve(LATENCY_MAX_PERIODS.saturating_sub(state.past.len()));
        Ok(Self {
            mpc: Mpc::new(state.settings.mpc)?,
            direction: state.anpm.offline().major_direction(),
            state,
        })
    }
}

impl Controller {
    /// A controller for the wire a model file describes, starting at ambient temperature, on
    /// the major loop, in MPC mode.
    pub fn new(model: &ModelFile, settings: ControllerSettings) -> Result<Self, Error> {
        let settings = settings.validated()?;
        let npm = model.to_npm()?;
        let thermal = model.thermal;
        let t0 = thermal.ambient_c;
        let state = ControllerState {
            memory: npm.init(t0),
            memory_offline: npm.init(t0),
            anpm: Anpm::new(npm, settings.ekf)?,
            pid: Pid::new(settings.pid)?,
            settings,
            thermal,
            mode: Mode::Mpc,
            t_est: t0,
            u_prev: 0.0,
            bias: 0.0,
            h_scale: 1.0,
            correction_mean: 0.0,
            trend: Trend::new(&settings.correction),
            lost: LostTest::default(),
            t_hold: f64::NAN,
            last_setpoint: f64::NAN,
            last_strain: f64::NAN,
            over_temperature: false,
            steps: 0,
            current_cap_a: f64::NAN,
            past: empty_past(),
        };
        Self::try_from(state)
    }

    /// Restarts at temperature `t0` (C) on the major loop, zero current, the offline model.
    pub fn reset(&mut self, t0: f64) {
        let s = &mut self.state;
        let t0 = if t0.is_finite() {
            t0
        } else {
            s.thermal.ambient_c
        };
        s.anpm.reset_to_offline();
        s.memory = s.anpm.npm().init(t0);
        s.memory_offline = s.anpm.offline().init(t0);
        s.pid.reset();
        s.t_est = t0;
        s.u_prev = 0.0;
        s.bias = 0.0;
        s.h_scale = 1.0;
        s.correction_mean = 0.0;
        s.trend = Trend::new(&s.settings.correction);
        s.lost = LostTest::default();
        s.t_hold = f64::NAN;
        s.last_setpoint = f64::NAN;
        s.last_strain = f64::NAN;
        s.over_temperature = false;
        s.steps = 0;
        s.past.clear();
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.state.mode
    }

    /// Switches mode; the PID is switched in bumplessly from the current being applied.
    pub fn set_mode(&mut self, mode: Mode) {
        let s = &mut self.state;
        if mode == Mode::Pid && s.mode != Mode::Pid {
            s.pid
                .bumpless(s.u_prev, s.last_setpoint, s.last_strain, 0.0);
        }
        s.mode = mode;
    }

    /// New PID gains while running (`smactl pid`), in any mode: bumpless in `pid` mode (the next
    /// step goes on from the current applied now, [`Pid::retune`]); in the others they are the
    /// gains the PID is switched in with. Returns the PID settings now in force; gains the
    /// PID settings refuse change nothing (the error names the field and the value).
    pub fn set_pid_gains(&mut self, gains: &PidGains) -> Result<PidSettings, Error> {
        let s = &mut self.state;
        let new = s.settings.pid.with_gains(gains)?;
        s.pid
            .retune(new, s.u_prev, s.last_setpoint, s.last_strain)?;
        s.settings.pid = new;
        Ok(new)
    }

    /// The settings in force (limits copied into the MPC and PID settings).
    pub fn settings(&self) -> &ControllerSettings {
        &self.state.settings
    }

    /// The thermal parameters of the model.
    pub fn thermal(&self) -> &ThermalParams {
        &self.state.thermal
    }

    /// The adaptive model.
    pub fn anpm(&self) -> &Anpm {
        &self.state.anpm
    }

    /// Estimated temperature, C.
    pub fn temperature(&self) -> f64 {
        self.state.t_est
    }

    /// The on-line convection multiplier on the model's `h0` and `h2` (1 until it has learnt).
    pub fn convection_scale(&self) -> f64 {
        self.state.h_scale
    }

    /// Caps the command at `cap_a` from the next step on (a negative cap is 0; NaN or inf: no
    /// cap): the caller's output ramp after a fault is cleared. Below `u_min_a` the command may
    /// go under `u_min_a`; the thermal estimate follows the capped current, which is what was
    /// applied. `reset` keeps the cap.
    pub fn set_current_cap(&mut self, cap_a: f64) {
        self.state.current_cap_a = if cap_a.is_finite() {
            cap_a.max(0.0)
        } else {
            f64::NAN
        };
    }

    /// The cap in force (NaN: none), A.
    pub fn current_cap(&self) -> f64 {
        self.state.current_cap_a
    }

    /// The last current commanded, A.
    pub fn last_command(&self) -> f64 {
        self.state.u_prev
    }

    /// Number of steps since construction or reset.
    pub fn steps(&self) -> u64 {
        self.state.steps
    }

    /// The output correction in force (the MPC's `bias`), strain.
    pub fn bias(&self) -> f64 {
        self.state.bias
    }

    /// The strain noise variance the output correction estimates on line, strain^2.
    pub fn noise_var(&self) -> f64 {
        self.state.trend.noise_var
    }

    /// What the MPC predicts from the state after the last step for the currents `currents`
    /// (`currents[j]` applied during the `j`-th period from now; the last one held): `out[j]`
    /// is the strain `j + 1` periods ahead, the adapted NPM plus the output correction.
    /// `t` is the temperature the last step's MPC started from (its `temperature_c`) and `r`
    /// the resistance, ohms (NaN: the model's). Allocation-free.
    pub fn predict_ahead(&self, t: f64, r: f64, currents: &[f64], out: &mut [f64]) {
        let s = &self.state;
        let r = if r.is_finite() && r > 0.0 {
            r
        } else {
            s.thermal.resistance_ohm
        };
        let input = MpcInput {
            t,
            memory: &s.memory,
            u_prev: s.u_prev,
            r,
            bias: s.bias,
            setpoints: &[],
            t_hold: f64::NAN,
        };
        let thermal = s.thermal.with_convection_scale(s.h_scale);
        self.mpc
            .predict_outputs(s.anpm.npm(), &thermal, &input, currents, out);
    }

    /// The whole control step (see the module docs). Never panics, never allocates.
    pub fn step(&mut self, x: &StepInput) -> StepOutput {
        let mut out = StepOutput::empty();
        let s = &mut self.state;
        s.steps += 1;
        // 1. Temperature from the current that was applied during the last period.
        let r = if x.resistance_ohm.is_finite() && x.resistance_ohm > 0.0 {
            x.resistance_ohm
        } else {
            s.thermal.resistance_ohm
        };
        let thermal = s.thermal.with_convection_scale(s.h_scale);
        let t_free = thermal.step(s.t_est, s.u_prev, r, s.settings.ts);
        let t_next = latent_step(s.anpm.npm(), &s.memory, &thermal, s.t_est, t_free);
        // Finite state gives a finite estimate; keep the old one if it ever did not.
        if t_next.is_finite() {
            s.t_est = t_next;
        }
        let t = s.t_est;
        out.temperature_c = t;
        let cfg = s.settings;
        let sample_ok = x.valid
            && x.strain.is_finite()
            && x.strain >= cfg.strain_valid_min
            && x.strain <= cfg.strain_valid_max;
        // 1b. A reading `latency_s` old, advanced to now (judged valid as it was measured).
        let shifted;
        let x = match advanced(s, x, t) {
            Some(strain) => {
                shifted = StepInput { strain, ..*x };
                &shifted
            }
            None => x,
        };

        // 2./3. Model step, then adaptation on a valid sample.
        out.strain_pred_offline = s.anpm.offline().step(&mut s.memory_offline, t);
        if cfg.adapt && sample_ok {
            let (y_pred, rep) = s.anpm.step(&mut s.memory, t, x.strain);
            out.strain_pred = y_pred;
            report_ekf(&mut s.anpm, &rep, &mut out);
        } else {
            out.strain_pred = s.anpm.npm().step(&mut s.memory, t);
        }
        if cfg.latency_compensation && (x.latency_s.is_finite() || !s.past.is_empty()) {
            if s.past.len() >= LATENCY_MAX_PERIODS {
                s.past.pop_back();
            }
            s.past.push_front((t, s.memory));
        }
        let cc = cfg.correction;
        out.strain_pred_corrected = match cc.mode {
            CorrectionMode::Bias => out.strain_pred + s.bias,
            CorrectionMode::Trend => s.trend.predict(&cc, out.strain_pred),
        };
        if cfg.adapt && sample_ok {
            let (ea, eo) = (
                x.strain - out.strain_pred,
                x.strain - out.strain_pred_offline,
            );
            if s.lost.add(&cc, ea, eo, s.trend.noise_var) {
                s.anpm.reset_to_offline();
                out.model_reset = true;
                out.model_lost = true;
            }
        }

        // 3b. Temperature correction from the offline model's error where it has a slope.
        let (sp, n_sp) = setpoints(x);
        let held = Mpc::held(&sp[..n_sp], self.mpc.settings().n2);
        let gain = match (held, cfg.temperature_gain_held) {
            (true, Some(g)) => g,
            _ => cfg.temperature_gain,
        };
        if sample_ok && gain > 0.0 {
            let off = s.anpm.offline();
            let (y_off, slope) = off.output_slope(&off.active(&s.memory_offline), t);
            // A slope against the wire's direction is a fitting artefact (a curve's local
            // wiggle): following it would push the estimate the wrong way, faster than the
            // thermal model can pull it back, and pin it there (seen on the thin wire).
            let slope = if slope * self.direction > 0.0 {
                slope
            } else {
                0.0
            };
            let e = x.strain - y_off;
            let s0 = cfg.temperature_slope_min;
            let dt = gain * e * slope / (slope * slope + s0 * s0);
            let lim = cfg.temperature_step_max_c;
            if dt.is_finite() {
                let dt = dt.clamp(-lim, lim);
                s.t_est += dt;
                // The latency history's temperatures as known now: a correction moves the
                // estimate of then too, or a late reading's error would be corrected again at
                // every period of the delay (`advanced`).
                for (t_then, _) in s.past.iter_mut() {
                    *t_then += dt;
                }
                let a = if cfg.convection_tau_s > 0.0 {
                    (cfg.ts / cfg.convection_tau_s).min(1.0)
                } else {
                    1.0
                };
                s.correction_mean += a * (dt - s.correction_mean);
                let r = cfg.convection_range;
                let k = 1.0 - cfg.convection_gain * s.correction_mean;
                s.h_scale = (s.h_scale * k).clamp(1.0 / r, r);
            }
        }

        // 4. Output correction from the (adapted) model's error at this sample.
        // The trend filter runs when it is the correction or its noise estimate serves the
        // lost-model test; otherwise the step costs what it did before it.
        let trend_used = cc.mode == CorrectionMode::Trend || cc.lost_window > 0;
        if trend_used && !sample_ok {
            s.trend.miss();
        }
        if sample_ok {
            let post = s.anpm.predict(&s.memory, t);
            if trend_used {
                let next_start = if s.t_est.to_bits() == t.to_bits() {
                    post
                } else {
                    s.anpm.predict(&s.memory, s.t_est)
                };
                s.trend.update(&cc, out.strain_pred, next_start, x.strain);
            }
            match cc.mode {
                CorrectionMode::Bias if cfg.bias_gain > 0.0 => {
                    let err = x.strain - post;
                    if err.is_finite() {
                        let b = s.bias + cfg.bias_gain * (err - s.bias);
                        s.bias = b.clamp(-cfg.bias_max, cfg.bias_max);
                    }
                }
                CorrectionMode::Bias => {}
                CorrectionMode::Trend => {
                    // Against the model where the MPC's prediction starts (T(k) before the
                    // temperature correction, as the solve below takes it).
                    let b = s.trend.base(&cc) - post;
                    if b.is_finite() {
                        s.bias = b.clamp(-cfg.bias_max, cfg.bias_max);
                    }
                }
            }
        }
        out.bias = s.bias;
        out.convection_scale = s.h_scale;
        if sample_ok {
            s.last_strain = x.strain;
        }
        if x.setpoint.is_finite() {
            s.last_setpoint = x.setpoint;
        }

        // 6. Safety first, then 5. the command.
        if t > cfg.temperature_limit_c {
            s.over_temperature = true;
        } else if t < cfg.temperature_resume_c {
            s.over_temperature = false;
        }
        let fault = if s.over_temperature {
            Fault::OverTemperature
        } else if !sample_ok && s.mode != Mode::OpenLoop {
            Fault::SensorInvalid
        } else {
            self.command(x, t, r, (&sp[..n_sp], held), &mut out)
        };
        out.fault = fault;
        if fault != Fault::None {
            out.command_a = 0.0;
            self.state.pid.reset();
            self.state.t_hold = f64::NAN;
        } else if self.state.current_cap_a < out.command_a {
            // NaN (no cap) compares false: the command stands.
            out.command_a = self.state.current_cap_a;
        }
        self.state.u_prev = out.command_a;
        if !self.state.thermal.input.is_current() {
            out.power_w = self.state.thermal.input.power(out.command_a, r);
        }
        out
    }

    /// Chooses u(k) in the current mode; returns the fault, if any.
    /// `setpoints`: the MPC's (see [`setpoints`]) and whether they are held over its horizon.
    fn command(
        &mut self,
        x: &StepInput,
        t: f64,
        r: f64,
        (setpoints, held): (&[f64], bool),
        out: &mut StepOutput,
    ) -> Fault {
        let s = &mut self.state;
        let (lo, hi) = (s.settings.u_min_a, s.settings.u_max_a);
        // Only an MPC step that aims at a held setpoint leaves a target to hold on to.
        let t_hold = std::mem::replace(&mut s.t_hold, f64::NAN);
        match s.mode {
            Mode::OpenLoop => {
                if !x.open_loop_a.is_finite() {
                    return Fault::InvalidCommand;
                }
                // Open loop may go down to zero (below u_min), never above u_max.
                out.command_a = x.open_loop_a.clamp(0.0, hi);
                Fault::None
            }
            _ if !x.setpoint.is_finite() => Fault::InvalidCommand,
            Mode::Pid => {
                out.command_a = s.pid.step(x.setpoint, x.strain, 0.0).u.clamp(lo, hi);
                Fault::None
            }
            Mode::Mpc => {
                let input = MpcInput {
                    t,
                    memory: &s.memory,
                    u_prev: s.u_prev.clamp(lo, hi),
                    r,
                    bias: s.bias,
                    setpoints,
                    t_hold,
                };
                let thermal = s.thermal.with_convection_scale(s.h_scale);
                let sol = self.mpc.solve(s.anpm.npm(), &thermal, &input);
                s.t_hold = if held { sol.t_target } else { f64::NAN };
                out.mpc_cost = sol.cost;
                out.mpc_iterations = sol.iterations as u32;
                if sol.status.is_fault() {
                    return Fault::SolveFailed;
                }
                out.command_a = sol.u.clamp(lo, hi);
                Fault::None
            }
        }
    }
}

/// The temperature after a step whose heat-only estimate is `t_free`, with the latent heat of
/// the fraction the model says transforms on the way (the MPC's prediction does the same).
fn latent_step(npm: &Npm, mem: &Memory, th: &ThermalParams, t: f64, t_free: f64) -> f64 {
    if th.latent_heat_j_per_g <= 0.0 {
        return t_free;
    }
    let dy = npm.step(&mut { *mem }, t_free) - npm.step(&mut { *mem }, t);
    t + (t_free - t) * th.latent_factor(t_free - t, dy, npm.major_span())
}

/// Copies an EKF report into the step output; a diverged model falls back to the offline one.
fn report_ekf(anpm: &mut Anpm, rep: &EkfReport, out: &mut StepOutput) {
    out.ekf_innovation = rep.innovation;
    out.ekf_p_trace = rep.p_trace;
    out.ekf_status = match rep.status {
        EkfStatus::Updated => 0,
        EkfStatus::Skipped(_) => 1,
        EkfStatus::Rejected(_) => 2,
    };
    if rep.diverged {
        anpm.reset_to_offline();
        out.model_reset = true;
    }
}

/// Steps every controller with its input, writing the outputs: the batch step for instruments
/// with several wires. Lengths must match; a mismatch is an error and nothing is stepped.
pub fn step_batch(
    ctrls: &mut [Controller],
    inputs: &[StepInput],
    outputs: &mut [StepOutput],
) -> Result<(), Error> {
    if ctrls.len() != inputs.len() || ctrls.len() != outputs.len() {
        return Err(Error::InvalidInput(format!(
            "batch step: {} controllers, {} inputs, {} outputs",
            ctrls.len(),
            inputs.len(),
            outputs.len()
        )));
    }
    for ((c, x), o) in ctrls.iter_mut().zip(inputs).zip(outputs.iter_mut()) {
        *o = c.step(x);
    }
    Ok(())
}

/// The reading advanced over its latency, a Smith predictor on the model: `d = latency_s / ts`
/// periods (at most [`LATENCY_MAX_PERIODS`]; a fraction interpolated between two periods),
/// `y(k) = y_measured + y_model(k) - y_model(k - d)`, both predictions made with the model in
/// force now (its curves as adapted so far) from the memory and temperature of then and of now
/// (the temperature estimate, stepped with the commands applied since, is the state
/// propagated over the delay; the temperature of then carries the corrections made since, so
/// that the difference is the model's own change over the delay and a correction is not
/// repeated at every period of it). The EKF's innovation is then the reading against the
/// prediction of when it was taken, and the MPC starts from now. None: nothing to compensate
/// (off, no latency, no history yet, or a non-finite result).
fn advanced(s: &ControllerState, x: &StepInput, t: f64) -> Option<f64> {
    let lat = x.latency_s;
    if !(s.settings.latency_compensation && lat > 0.0 && lat.is_finite()) {
        return None;
    }
    let oldest = *s.past.back()?;
    let d = (lat / s.settings.ts).min(LATENCY_MAX_PERIODS as f64);
    let whole = d.floor();
    let at = |j: usize| -> f64 {
        let (tj, m) = match j {
            0 => (t, s.memory),
            _ => *s.past.get(j - 1).unwrap_or(&oldest),
        };
        s.anpm.predict(&m, tj)
    };
    let now = at(0);
    let j = whole as usize;
    let frac = d - whole;
    let then = if frac > 0.0 {
        at(j) + frac * (at(j + 1) - at(j))
    } else {
        at(j)
    };
    let y = x.strain + (now - then);
    y.is_finite().then_some(y)
}

/// The MPC's setpoints `y_d(k), y_d(k+1), ..`: the setpoint, then its preview; the array and
/// how much of it is used.
fn setpoints(x: &StepInput) -> ([f64; PREVIEW_MAX + 1], usize) {
    let pv = x.preview.as_slice();
    let mut sp = [x.setpoint; PREVIEW_MAX + 1];
    sp[1..=pv.len()].copy_from_slice(pv);
    (sp, pv.len() + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::example::{input, ExampleWire};
    use crate::preisach::tests::synthetic;
    use proptest::prelude::*;

    fn model() -> ModelFile {
        ModelFile::from_npm(ThermalParams::thesis(), &synthetic())
    }

    /// Closed loop on the controller's own model (thermal + NPM) as the plant.
    struct ModelPlant(ExampleWire);

    impl ModelPlant {
        fn new() -> Self {
            Self(ExampleWire::new(1.0, 0.0, 0))
        }
        fn step(&mut self, u: f64) -> f64 {
            self.0.step(u, 0.03)
        }
    }

    /// The staircase closed on the controller's own model read `delay` periods late (each
    /// reading `delay * ts` old, said so in `latency_s`): (tracking RMS of the wire's strain
    /// now, RMS of the EKF's innovation).
    fn delayed_loop(compensate: bool, delay: usize) -> (f64, f64) {
        let settings = ControllerSettings {
            latency_compensation: compensate,
            ..ControllerSettings::default()
        };
        let mut c = Controller::new(&model(), settings).unwrap();
        let mut plant = ModelPlant::new();
        let (mut u, mut seen) = (0.0, std::collections::VecDeque::new());
        let (mut track, mut innov, mut n) = (0.0, 0.0, 0.0);
        for (k, sp) in [0.02, 0.035, 0.025, 0.04, 0.03]
            .iter()
            .flat_map(|&sp| [sp; 150])
            .enumerate()
        {
            let y = plant.step(u);
            seen.push_back(y);
            let late = if seen.len() > delay {
                seen.pop_front().unwrap()
            } else {
                seen[0]
            };
            let x = StepInput {
                latency_s: delay as f64 * 0.03,
                ..input(late, sp)
            };
            let out = c.step(&x);
            u = out.command_a;
            if k >= 150 {
                track += (y - sp) * (y - sp);
                innov += out.ekf_innovation.powi(2);
                n += 1.0;
            }
        }
        ((track / n).sqrt(), (innov / n).sqrt())
    }

    #[test]
    fn a_late_reading_is_advanced_by_the_models_change_over_the_delay() {
        // Without a latency the step is as it was: the same outputs bit for bit.
        let (plain, zero) = (delayed_loop(true, 0), delayed_loop(false, 0));
        assert_eq!(plain.0.to_bits(), zero.0.to_bits());
        for delay in [2, 4] {
            let (on, off) = (delayed_loop(true, delay), delayed_loop(false, delay));
            // On its own model the compensated reading is the strain now: the innovation is
            // the reading against the prediction of when it was taken, near zero.
            assert!(
                on.1 < 0.2 * off.1,
                "delay {delay}: innovation {on:?} vs {off:?}"
            );
            // And the loop is the undelayed one (to rounding): the plant is the model, so the
            // advanced reading is the strain now. (Uncompensated, 2 periods late: 0.00520
            // against 0.00658: a perfect model has nothing to learn from its feedback.)
            let gap = (on.0 - plain.0).abs();
            assert!(
                gap < 1e-9,
                "delay {delay}: tracking {on:?} vs none {plain:?}"
            );
            assert!((off.0 - plain.0).abs() > 1e-5, "delay {delay}: {off:?}");
        }
    }

    #[test]
    fn the_latency_history_is_in_the_snapshot_and_bounded() {
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        let before = serde_json::to_string(&c).unwrap();
        assert!(
            !before.contains("past"),
            "no latency, no history in the snapshot"
        );
        for k in 0..20 {
            let x = StepInput {
                latency_s: 0.05,
                ..input(0.02 + 1e-4 * f64::from(k), 0.03)
            };
            c.step(&x);
        }
        assert_eq!(c.state.past.len(), LATENCY_MAX_PERIODS);
        let mut d: Controller = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        let x = StepInput {
            latency_s: 0.05,
            ..input(0.03, 0.03)
        };
        let (a, b) = (format!("{:?}", c.step(&x)), format!("{:?}", d.step(&x)));
        assert_eq!(a, b, "a restored controller continues bit for bit");
        c.reset(30.0);
        assert!(c.state.past.is_empty());
    }

    fn track(c: &mut Controller, setpoints: &[f64], per: usize) -> Vec<(f64, f64)> {
        let mut plant = ModelPlant::new();
        let mut u = 0.0;
        let mut trace = Vec::new();
        for &sp in setpoints {
            for _ in 0..per {
                let y = plant.step(u);
                let out = c.step(&input(y, sp));
                u = out.command_a;
                trace.push((y, sp));
            }
        }
        trace
    }

    #[test]
    fn tracks_up_and_down_across_the_dead_band_in_both_modes() {
        for mode in [Mode::Mpc, Mode::Pid] {
            let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
            c.set_mode(mode);
            let trace = track(&mut c, &[0.02, 0.035, 0.008, 0.03], 1500);
            // The last 300 samples of each 45 s segment are settled.
            for seg in 0..4 {
                let tail = &trace[seg * 1500 + 1200..(seg + 1) * 1500];
                let rms = (tail.iter().map(|(y, r)| (y - r).powi(2)).sum::<f64>()
                    / tail.len() as f64)
                    .sqrt();
                assert!(rms < 1e-3, "{mode:?} segment {seg}: settled rms {rms}");
            }
        }
    }

    #[test]
    fn a_pwm_input_tracks_in_duty_and_logs_its_power() {
        use crate::thermal::Drive;
        let vs = 12.0;
        let mut m = model();
        m.thermal.input = Drive::pwm(vs);
        let th = m.thermal;
        let r = th.resistance_ohm;
        // The thesis's 0.15-0.5 A carried over to a duty of 12 V.
        let (lo, hi) = (0.15f64 * 0.15 * r * r / 144.0, 0.5f64 * 0.5 * r * r / 144.0);
        let s = ControllerSettings {
            u_min_a: lo,
            u_max_a: hi,
            ..ControllerSettings::default()
        };
        let mut c = Controller::new(&m, s).unwrap();
        let mut plant = ModelPlant::new();
        let mut d: f64 = 0.0;
        let mut tail = Vec::new();
        for k in 0..3000 {
            // The plant is heated by the same power: the current sqrt(D) Vs / R.
            let y = plant.step(d.sqrt() * vs / r);
            let out = c.step(&input(y, 0.02));
            d = out.command_a;
            assert!((lo..=hi).contains(&d), "{d}");
            assert!((out.power_w - d * vs * vs / r).abs() <= 1e-12 * (1.0 + out.power_w));
            if k >= 2500 {
                tail.push(y - 0.02);
            }
        }
        let rms = (tail.iter().map(|e| e * e).sum::<f64>() / tail.len() as f64).sqrt();
        assert!(rms < 1e-3, "settled rms {rms}");
        // The current input logs no power (its logs keep their fields); a duty above 1 is
        // refused.
        let mut cur = Controller::new(&model(), ControllerSettings::default()).unwrap();
        assert!(cur.step(&input(0.03, 0.02)).power_w.is_nan());
        let s = ControllerSettings {
            u_min_a: 0.1,
            u_max_a: 1.5,
            ..ControllerSettings::default()
        };
        let e = Controller::new(&m, s).unwrap_err().to_string();
        assert!(e.contains("duty"), "{e}");
    }

    #[test]
    fn a_settled_hold_keeps_its_target_and_anything_else_drops_it() {
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        // The camera's noise: the estimate dithers, the last target stays.
        let mut plant = ModelPlant(ExampleWire::new(1.0, 4e-4, 1));
        let mut u = 0.0;
        let mut targets = Vec::new();
        for _ in 0..1500 {
            let y = plant.step(u);
            u = c.step(&input(y, 0.02)).command_a;
            targets.push(c.state.t_hold);
        }
        // Settled: over the last 10 s the target changes a few times (5 here; a new one when
        // the bias or the adapted model moves the old one out of the band), not at every
        // sample as the noisy estimate does (332 of 332 with the last target ignored).
        let last = &targets[targets.len() - 333..];
        let changes = last
            .windows(2)
            .filter(|w| w[0].to_bits() != w[1].to_bits())
            .count();
        assert!(
            last.iter().all(|t| t.is_finite()) && changes <= 20,
            "{changes} changes"
        );
        // A moving preview, an open-loop step, a fault: no target to keep.
        let held = c.clone();
        let x = StepInput {
            preview: Preview::from_slice(&[0.021; 6]),
            ..input(plant.step(u), 0.02)
        };
        c.step(&x);
        assert!(c.state.t_hold.is_nan());
        for (mode, x) in [
            (Mode::OpenLoop, input(0.02, 0.02)),
            (Mode::Mpc, input(f64::NAN, 0.02)),
        ] {
            let mut d = held.clone();
            d.set_mode(mode);
            d.step(&x);
            assert!(d.state.t_hold.is_nan(), "{mode:?}");
        }
    }

    /// Estimates of a closed loop on a wire that cools 1.3 x faster than the model (so the
    /// temperature correction has work), the setpoint held or moving over the horizon.
    fn estimates(settings: ControllerSettings, moving: bool) -> Vec<f64> {
        let mut c = Controller::new(&model(), settings).unwrap();
        let mut plant = ModelPlant(ExampleWire::new(1.3, 0.0, 0));
        let (mut u, mut t) = (0.0, Vec::new());
        for k in 0..3000 {
            let sp = if k < 1500 { 0.03 } else { 0.02 };
            let mut x = input(plant.step(u), sp);
            if moving {
                x.preview = Preview::from_slice(&[sp + 1e-4; 6]);
            }
            u = c.step(&x).command_a;
            t.push(c.temperature());
        }
        t
    }

    #[test]
    fn a_held_setpoint_takes_the_held_temperature_gain() {
        let d = ControllerSettings::default();
        let strong = ControllerSettings {
            temperature_gain_held: None,
            ..d
        };
        let weak = ControllerSettings {
            temperature_gain: 0.02,
            temperature_gain_held: None,
            ..d
        };
        assert_eq!(d.temperature_gain_held, Some(0.02));
        // Held: the default corrects exactly as a controller at 0.02 throughout ...
        let held = estimates(d, false);
        assert_eq!(held, estimates(weak, false));
        assert_ne!(held, estimates(strong, false), "the correction never acted");
        // ... moving: exactly as one at 0.2 throughout.
        assert_eq!(estimates(d, true), estimates(strong, true));
        // Null in JSON falls back to temperature_gain; a negative gain is refused by name.
        let s = ControllerSettings::from_json_over(&d, r#"{"temperature_gain_held": null}"#);
        assert_eq!(s.unwrap().temperature_gain_held, None);
        let bad = ControllerSettings::from_json_over(&d, r#"{"temperature_gain_held": -1}"#);
        assert!(bad
            .unwrap_err()
            .to_string()
            .contains("temperature_gain_held"));
    }

    #[test]
    fn convection_multiplier_learns_a_stronger_cooling() {
        for (gain, expect_learnt) in [(0.01, true), (0.0, false)] {
            let settings = ControllerSettings {
                convection_gain: gain,
                ..ControllerSettings::default()
            };
            let mut c = Controller::new(&model(), settings).unwrap();
            let mut plant = ModelPlant(ExampleWire::new(1.3, 0.0, 0));
            let (mut u, mut last) = (0.0, Vec::new());
            // A slow sine through the transformation: the strain error has slope to work on.
            for k in 0..20_000 {
                let sp = 0.02 + 0.012 * (k as f64 * 0.03 * 0.05 * std::f64::consts::TAU).sin();
                let y = plant.step(u);
                u = c.step(&input(y, sp)).command_a;
                if k >= 16_000 {
                    last.push(c.convection_scale());
                }
            }
            let mean = last.iter().sum::<f64>() / last.len() as f64;
            assert!((0.5..=2.0).contains(&mean));
            if expect_learnt {
                assert!(mean > 1.1, "gain {gain}: multiplier {mean}, truth 1.3");
            } else {
                assert_eq!(mean, 1.0);
            }
        }
    }

    #[test]
    fn preview_is_cut_at_its_limit_and_at_the_first_bad_value() {
        assert!(Preview::NONE.as_slice().is_empty());
        let long: Vec<f64> = (0..50).map(f64::from).collect();
        assert_eq!(Preview::from_slice(&long).as_slice(), &long[..PREVIEW_MAX]);
        let bad = [0.01, 0.02, f64::NAN, 0.03];
        assert_eq!(Preview::from_slice(&bad).as_slice(), &[0.01, 0.02]);
        assert!(Preview::from_slice(&[f64::INFINITY]).as_slice().is_empty());
    }

    #[test]
    fn mpc_uses_the_preview_and_the_pid_ignores_it() {
        // Holding 0.02 mid transformation, then the reference ahead rises (cooler wire): with
        // the preview the MPC lowers the current before the setpoint itself moves.
        for (mode, differs) in [(Mode::Mpc, true), (Mode::Pid, false)] {
            let mut a = Controller::new(&model(), ControllerSettings::default()).unwrap();
            a.set_mode(mode);
            track(&mut a, &[0.02], 1500);
            let mut b = a.clone();
            let y = 0.02;
            let plain = a.step(&input(y, 0.02)).command_a;
            let ahead: Vec<f64> = (1..=6).map(|j| 0.02 + 0.002 * f64::from(j)).collect();
            let x = StepInput {
                preview: Preview::from_slice(&ahead),
                ..input(y, 0.02)
            };
            let previewed = b.step(&x).command_a;
            if differs {
                assert!(previewed < plain, "{mode:?}: {previewed} vs {plain}");
            } else {
                assert_eq!(previewed, plain, "{mode:?}");
            }
        }
    }

    #[test]
    fn current_cap_limits_the_command_and_is_kept_over_reset() {
        for mode in [Mode::Mpc, Mode::Pid, Mode::OpenLoop] {
            let mut free = Controller::new(&model(), ControllerSettings::default()).unwrap();
            free.set_mode(mode);
            let mut capped = free.clone();
            capped.set_current_cap(0.05);
            capped.reset(25.0);
            assert_eq!(capped.current_cap(), 0.05);
            free.reset(25.0);
            let x = StepInput {
                open_loop_a: 0.4,
                latency_s: f64::NAN,
                ..input(0.0, 0.04)
            };
            let (a, b) = (free.step(&x), capped.step(&x));
            assert!(a.command_a > 0.05, "{mode:?}: {}", a.command_a);
            assert_eq!((b.command_a, b.fault), (0.05, Fault::None), "{mode:?}");
            assert_eq!(capped.last_command(), 0.05);
            // Lifted: the same step as without one; negative is 0, inf or NaN is none.
            capped.set_current_cap(f64::INFINITY);
            assert!(capped.current_cap().is_nan());
            capped.set_current_cap(-1.0);
            assert_eq!(capped.step(&x).command_a, 0.0);
        }
    }

    #[test]
    fn invalid_sensor_and_over_temperature_zero_the_current() {
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        let out = c.step(&input(f64::NAN, 0.02));
        assert_eq!((out.command_a, out.fault), (0.0, Fault::SensorInvalid));
        let out = c.step(&StepInput {
            preview: Preview::NONE,
            valid: false,
            ..input(0.03, 0.02)
        });
        assert_eq!(out.fault, Fault::SensorInvalid);
        let out = c.step(&input(0.5, 0.02));
        assert_eq!(out.fault, Fault::SensorInvalid, "out of the valid range");
        let out = c.step(&input(0.03, f64::NAN));
        assert_eq!((out.command_a, out.fault), (0.0, Fault::InvalidCommand));
        // Open loop at full current heats past the limit: the current is cut, then resumes
        // only below the resume temperature.
        let settings = ControllerSettings {
            temperature_limit_c: 80.0,
            temperature_resume_c: 60.0,
            ..Default::default()
        };
        let mut c = Controller::new(&model(), settings).unwrap();
        c.set_mode(Mode::OpenLoop);
        let mut cut = false;
        for _ in 0..2000 {
            let out = c.step(&StepInput {
                preview: Preview::NONE,
                open_loop_a: 0.5,
                latency_s: f64::NAN,
                ..input(0.03, 0.02)
            });
            if out.fault == Fault::OverTemperature {
                cut = true;
                assert_eq!(out.command_a, 0.0);
            }
            assert!(c.temperature() < 82.0, "T = {}", c.temperature());
        }
        assert!(cut);
    }

    #[test]
    fn settings_merge_over_presets_and_name_bad_keys() {
        let base = ControllerSettings::default();
        let s = ControllerSettings::from_json_over(&base, r#"{"u_max_a": 0.4, "mpc": {"n2": 50}}"#)
            .unwrap();
        assert_eq!((s.u_max_a, s.mpc.n2, s.mpc.u_max), (0.4, 50, 0.4));
        assert_eq!(s.mpc.nu, base.mpc.nu);
        let e = ControllerSettings::from_json_over(&base, r#"{"mpc": {"n22": 5}}"#).unwrap_err();
        assert!(
            e.to_string().contains("controller.mpc") && e.to_string().contains("n22"),
            "{e}"
        );
        let e = ControllerSettings::from_json_over(&base, r#"{"u_min_a": 0.6}"#).unwrap_err();
        assert!(e.to_string().contains("u_min_a"), "{e}");
        assert!(ControllerSettings::preset("thesis").is_ok());
        assert!(ControllerSettings::preset("nope").is_err());
    }

    #[test]
    fn a_snapshot_with_nothing_held_restores() {
        // Before the first sample (no setpoint, no strain yet) and on a moving reference (no
        // target held): the NaNs go out as JSON nulls and come back as NaNs.
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        for step in [false, true] {
            if step {
                c.step(&StepInput {
                    preview: Preview::from_slice(&[0.021; 6]),
                    ..input(0.03, 0.02)
                });
                assert!(c.state.t_hold.is_nan());
            }
            let text = serde_json::to_string(&c).unwrap();
            let back: Controller = serde_json::from_str(&text).unwrap();
            assert_eq!(serde_json::to_string(&back).unwrap(), text);
            assert_eq!(back.state.last_setpoint.is_nan(), !step);
        }
    }

    #[test]
    fn a_snapshot_with_a_negative_current_cap_is_refused() {
        // Found by fuzz_props (snapshot_json_is_refused_or_safe at 9,709 cases): a cap of
        // -9.2e-164 in the text was restored and the next command was -9.2e-164 A.
        let c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        let mut doc: serde_json::Value = serde_json::to_value(&c).unwrap();
        for cap in [
            serde_json::json!(-9.247949842519291e-164),
            serde_json::json!(-1.0),
        ] {
            doc["current_cap_a"] = cap;
            let e = serde_json::from_value::<Controller>(doc.clone()).unwrap_err();
            assert!(e.to_string().contains("current_cap_a"), "{e}");
        }
        doc["current_cap_a"] = serde_json::json!(0.2);
        assert!(serde_json::from_value::<Controller>(doc).is_ok());
    }

    #[test]
    fn snapshot_mid_run_continues_bit_for_bit() {
        let mut a = Controller::new(&model(), ControllerSettings::default()).unwrap();
        let mut plant = ModelPlant::new();
        let mut u = 0.0;
        for k in 0..700 {
            let y = plant.step(u);
            u = a
                .step(&input(y, if k < 300 { 0.02 } else { 0.03 }))
                .command_a;
        }
        let text = serde_json::to_string(&a).unwrap();
        let mut b: Controller = serde_json::from_str(&text).unwrap();
        let mut plant_b = ModelPlant(plant.0.clone());
        let (mut ua, mut ub) = (u, u);
        for _ in 0..500 {
            let (ya, yb) = (plant.step(ua), plant_b.step(ub));
            let (oa, ob) = (a.step(&input(ya, 0.012)), b.step(&input(yb, 0.012)));
            assert_eq!(oa.command_a.to_bits(), ob.command_a.to_bits());
            assert_eq!(oa.strain_pred.to_bits(), ob.strain_pred.to_bits());
            (ua, ub) = (oa.command_a, ob.command_a);
        }
    }

    #[test]
    fn pid_gains_change_bumplessly_and_bad_ones_change_nothing() {
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        c.set_mode(Mode::Pid);
        let mut plant = ModelPlant::new();
        let (mut u, mut y) = (0.0, 0.0);
        for k in 0..600 {
            y = plant.step(u);
            u = c
                .step(&input(y, if k < 300 { 0.02 } else { 0.03 }))
                .command_a;
        }
        let before = serde_json::to_string(&c).unwrap();
        // Refused: the error names the field and the value, and nothing changed.
        let bad = PidGains {
            kp: Some(-10.0),
            ti: Some(-1.0),
            ..PidGains::default()
        };
        let e = c.set_pid_gains(&bad).unwrap_err().to_string();
        assert!(e.contains("pid.ti") && e.contains("-1"), "{e}");
        assert_eq!(serde_json::to_string(&c).unwrap(), before);
        // Accepted: the next step on the same reading goes on from the current applied now,
        // although the proportional term alone would move it by (kp' - kp) e.
        let old = c.settings().pid;
        let gains = PidGains {
            kp: Some(old.kp * 3.0),
            ti: Some(2.0),
            td: Some(0.0),
            ..PidGains::default()
        };
        let new = c.set_pid_gains(&gains).unwrap();
        assert_eq!(
            (new.kp, new.ti, new.td, new.tt),
            (old.kp * 3.0, 2.0, 0.0, old.tt)
        );
        assert_eq!(
            (new.ts, new.u_min, new.u_max),
            (old.ts, old.u_min, old.u_max)
        );
        assert_eq!(c.settings().pid, new);
        let e = 0.03 - y;
        assert!(((new.kp - old.kp) * e).abs() > 1e-6, "a jump to hide: {e}");
        let next = c.step(&input(y, 0.03)).command_a;
        assert!((next - u).abs() < 1e-12, "{next} after {u}");
        // The snapshot (gains included) restores.
        let text = serde_json::to_string(&c).unwrap();
        let back: Controller = serde_json::from_str(&text).unwrap();
        assert_eq!(back.settings().pid, new);
    }

    #[test]
    fn batch_checks_lengths_and_steps_each() {
        let c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        let mut ctrls = vec![c.clone(), c.clone(), c];
        let inputs = [input(0.04, 0.02), input(0.04, 0.03), input(f64::NAN, 0.02)];
        let mut outs = [StepOutput::empty(); 3];
        step_batch(&mut ctrls, &inputs, &mut outs).unwrap();
        assert_eq!(outs[2].fault, Fault::SensorInvalid);
        assert_eq!(outs[0].fault, Fault::None);
        assert!(step_batch(&mut ctrls, &inputs[..2], &mut outs).is_err());
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1.0f64..1.0,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(1e300),
            Just(-1e300)
        ]
    }

    proptest! {
        /// No input makes the step panic; the command is always 0 or within the limits.
        #[test]
        fn any_input_is_safe(
            xs in proptest::collection::vec((any_f64(), any_f64(), any_f64(), any::<bool>(), any_f64()), 1..60),
            mode in 0usize..3,
            cap in prop_oneof![Just(f64::NAN), any_f64()],
        ) {
            let s = ControllerSettings::default();
            let mut c = Controller::new(&model(), s).unwrap();
            c.set_mode([Mode::Mpc, Mode::Pid, Mode::OpenLoop][mode]);
            c.set_current_cap(cap);
            for (strain, setpoint, r, valid, ol) in xs {
                let out = c.step(&StepInput {
                    preview: Preview::NONE,
                    strain,
                    setpoint,
                    resistance_ohm: r,
                    valid,
                    open_loop_a: ol,
                    latency_s: f64::NAN,
                });
                prop_assert!(out.command_a == 0.0 || (out.command_a >= 0.0 && out.command_a <= s.u_max_a));
                let cap = c.current_cap();
                prop_assert!(cap.is_nan() || out.command_a <= cap);
                if c.mode() != Mode::OpenLoop && out.fault == Fault::None && (cap.is_nan() || cap >= s.u_min_a) {
                    prop_assert!(out.command_a >= s.u_min_a);
                }
                prop_assert!(c.temperature().is_finite());
            }
        }
    }
}
