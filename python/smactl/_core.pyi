"""Typed stubs of the compiled core `smactl._core` (crates/smactl-py)."""

from collections.abc import Mapping, Sequence
from typing import Any, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str

class SmactlError(ValueError):
    """An error reported by the smactl core; the message names the field and the value."""

class InvalidInputError(SmactlError):
    """An argument or parameter outside its domain (the message names it and the value seen)."""

class ModelFileError(SmactlError):
    """A model file, snapshot or table that could not be parsed or failed validation."""

class NumericalError(SmactlError):
    """A numerical procedure that failed (singular system, no convergence)."""

# ---- thermal ----------------------------------------------------------------------------

@final
class ThermalParams:
    """Thermal parameters of one wire (Table 2.1 by default) and the model (2.18), (2.38)."""

    def __new__(
        cls,
        mass_g: float = 0.03166,
        cp_j_per_g_k: float = 0.8368,
        length_m: float = 0.1,
        diameter_m: float = 0.254e-3,
        ambient_c: float = 21.0,
        h0: float = 55.0,
        h2: float = 6e-5,
        resistance_ohm: float = 2.0,
        latent_heat_j_per_g: float = 0.0,
        input: str = "current",
        supply_v: float = 0.0,
    ) -> ThermalParams: ...
    @staticmethod
    def thesis() -> ThermalParams: ...
    @property
    def mass_g(self) -> float: ...
    @property
    def cp_j_per_g_k(self) -> float: ...
    @property
    def length_m(self) -> float: ...
    @property
    def diameter_m(self) -> float: ...
    @property
    def ambient_c(self) -> float: ...
    @property
    def h0(self) -> float: ...
    @property
    def h2(self) -> float: ...
    @property
    def resistance_ohm(self) -> float: ...
    @property
    def latent_heat_j_per_g(self) -> float: ...
    @property
    def input(self) -> str:
        """The input kind: "current", "voltage", "pwm" or "power"."""
    @property
    def supply_v(self) -> float:
        """Supply voltage of a pwm input, V (0 for the other kinds)."""
    @property
    def input_unit(self) -> str:
        """The input's unit: "A", "V", "duty" or "W"."""
    def with_input(self, input: str, supply_v: float = 0.0) -> ThermalParams: ...
    def power(self, u: float, r: float) -> float:
        """Electrical power (W) the input `u` delivers into `r` ohm."""
    def dpower_du(self, u: float, r: float) -> float: ...
    def input_for_power(self, p: float, r: float) -> float: ...
    def equivalent_current(self, u: float, r: float) -> float: ...
    def latent_factor(self, dt_free: float, dy: float, span: float) -> float: ...
    def derivative(self, t: float, u: float, r: float) -> float: ...
    def step(self, t: float, u: float, r: float, ts: float) -> float: ...
    def step_partials(
        self, t: float, u: float, r: float, ts: float
    ) -> tuple[float, float, float]: ...
    def steady_state(self, u: float, r: float) -> float: ...
    def steady_current(self, t: float, r: float) -> float: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> ThermalParams: ...

# ---- mlp --------------------------------------------------------------------------------

MLP_N_WEIGHTS: int

def mlp_value(w: Sequence[float], t: float) -> float: ...
def mlp_eval(w: Sequence[float], t: float) -> tuple[float, float, list[float]]: ...

# ---- preisach ---------------------------------------------------------------------------

MEMORY_CAPACITY: int

@final
class Npm:
    """The neural Preisach model (2.20)-(2.22) with its own memory of extrema."""

    def __new__(
        cls,
        foa_levels: Sequence[float],
        foa_weights: Sequence[Sequence[float]],
        fod_levels: Sequence[float],
        fod_weights: Sequence[Sequence[float]],
        reversal_eps_c: float = 0.0,
        t0: float | None = None,
    ) -> Npm: ...
    def reset(self, t0: float) -> None: ...
    def step(self, t: float) -> float: ...
    def run(self, temps: Sequence[float]) -> list[float]: ...
    def output(self, t: float) -> float: ...
    def active(self) -> dict[str, Any]: ...
    def memory(self) -> list[tuple[float, float]]: ...
    @property
    def overflows(self) -> int: ...
    def tables(self) -> dict[str, Any]: ...
    def snapshot(self) -> str: ...
    def restore(self, text: str) -> None: ...

# ---- classical --------------------------------------------------------------------------

CLASSICAL_CAPACITY: int

@final
class ClassicalPreisach:
    """Classical numerical Preisach model (2.6)-(2.14): FOD sample table plus memory state.

    `table[i][j] = f(levels[i], levels[j])` for `j <= i`; the state starts all relays down at
    `levels[0]`. Inputs outside the levels are clamped; NaN returns NaN and changes nothing.
    """

    def __new__(
        cls, levels: Sequence[float], table: Sequence[Sequence[float]]
    ) -> ClassicalPreisach: ...
    @staticmethod
    def from_fods(
        levels: Sequence[float], curves: Sequence[Sequence[tuple[float, float]]]
    ) -> ClassicalPreisach: ...
    def reset(self, t0: float) -> None: ...
    def step(self, t: float) -> float: ...
    def run(self, ts: Sequence[float]) -> list[float]: ...
    def output(self) -> float: ...
    def lookup(self, alpha: float, beta: float) -> float: ...
    def snapshot(self) -> str: ...
    def restore(self, text: str) -> None: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> ClassicalPreisach: ...
    @property
    def levels(self) -> list[float]: ...
    @property
    def table(self) -> list[list[float]]: ...
    @property
    def extrema(self) -> list[float]: ...
    @property
    def input(self) -> float: ...
    @property
    def overflows(self) -> int: ...

# ---- ekf --------------------------------------------------------------------------------

def ekf_settings(preset: str = "default") -> dict[str, Any]:
    """Settings of a preset: 'default' (measured for prediction, SI units) or 'thesis' (2.36)."""

@final
class Anpm:
    """Adaptive neural Preisach model: iterated EKF (2.23)-(2.33) on the active curve pair, with
    its own memory of extrema. `settings`: keys of `ekf_settings()` (missing ones default)."""

    def __new__(
        cls,
        foa_levels: Sequence[float],
        foa_weights: Sequence[Sequence[float]],
        fod_levels: Sequence[float],
        fod_weights: Sequence[Sequence[float]],
        settings: dict[str, Any] | None = None,
        reversal_eps_c: float = 0.0,
        t0: float | None = None,
    ) -> Anpm: ...
    def reset(self, t0: float) -> None: ...
    def step(self, t: float, y_meas: float) -> dict[str, Any]:
        """Keys: y_pred, innovation, innovation_post, status ('updated' | 'skipped' |
        'rejected'), reason (str | None), p_trace, iterations, diverged."""
    def run(self, temps: Sequence[float], ys: Sequence[float]) -> dict[str, list[Any]]: ...
    def predict(self, t: float) -> float: ...
    def tables(self) -> dict[str, Any]: ...
    def offline_tables(self) -> dict[str, Any]: ...
    def covariance(self) -> list[list[float]]: ...
    def curve_covariance(self, branch: str, i: int) -> list[list[float]]: ...
    def active_pair(self) -> tuple[str, int, int] | None: ...
    def settings(self) -> dict[str, Any]: ...
    def health(self) -> dict[str, int | bool]: ...
    @property
    def diverged(self) -> bool: ...
    def memory(self) -> tuple[list[tuple[float, float]], str]: ...
    def reset_to_offline(self) -> None: ...
    def snapshot(self) -> str: ...
    def restore(self, text: str) -> None: ...

# ---- mpc --------------------------------------------------------------------------------

MPC_NU_MAX: int

@final
class Mpc:
    """LM model predictive control (2.37)-(2.40) over the thermal model and an NPM.

    `settings` overrides fields of the preset (`"default"` or `"thesis"`); unknown keys are
    errors. The model (FOA/FOD tables) comes from `with_model` or `set_model`; the hysteresis
    memory is internal (`reset`, `observe`) or passed per call as a JSON snapshot.
    """

    def __new__(cls, settings: dict[str, object] | None = None, preset: str = "default") -> Mpc: ...
    @staticmethod
    def with_model(
        foa_levels: Sequence[float],
        foa_weights: Sequence[Sequence[float]],
        fod_levels: Sequence[float],
        fod_weights: Sequence[Sequence[float]],
        settings: dict[str, object] | None = None,
        preset: str = "default",
        thermal: ThermalParams | None = None,
        reversal_eps_c: float = 0.0,
    ) -> Mpc: ...
    def set_model(
        self,
        foa_levels: Sequence[float],
        foa_weights: Sequence[Sequence[float]],
        fod_levels: Sequence[float],
        fod_weights: Sequence[Sequence[float]],
        reversal_eps_c: float = 0.0,
    ) -> None: ...
    @property
    def thermal(self) -> ThermalParams: ...
    @thermal.setter
    def thermal(self, value: ThermalParams) -> None: ...
    @property
    def settings(self) -> dict[str, object]: ...
    @property
    def n_residuals(self) -> int: ...
    def reset(self, t0: float) -> float: ...
    def observe(self, t: float) -> float: ...
    def memory_json(self) -> str: ...
    def set_memory_json(self, text: str) -> None: ...
    def solve(
        self,
        t_est: float,
        u_prev: float,
        r: float,
        setpoint: float | Sequence[float],
        bias: float = 0.0,
        memory: str | None = None,
        trace: bool = False,
        t_hold: float | None = None,
    ) -> dict[str, object]: ...
    def feedforward(
        self,
        t_est: float,
        setpoint: float | Sequence[float],
        r: float,
        bias: float = 0.0,
        memory: str | None = None,
        t_hold: float | None = None,
    ) -> tuple[float, float]: ...
    def residuals(
        self,
        t_est: float,
        u_prev: float,
        r: float,
        setpoint: float | Sequence[float],
        u: Sequence[float],
        t_target: float,
        bias: float = 0.0,
        memory: str | None = None,
    ) -> tuple[list[float], list[list[float]]]: ...
    def cost(
        self,
        t_est: float,
        u_prev: float,
        r: float,
        setpoint: float | Sequence[float],
        u: Sequence[float],
        t_target: float,
        bias: float = 0.0,
        memory: str | None = None,
    ) -> float: ...

# ---- pid --------------------------------------------------------------------------------

@final
class Pid:
    """PID baseline on strain error: back-calculation anti-windup, derivative on measurement."""

    def __new__(cls, settings: dict[str, object] | None = None) -> Pid: ...
    @staticmethod
    def from_step_response(
        gain: float, tau: float, dead_time: float, ts: float, u_min: float, u_max: float
    ) -> dict[str, float]: ...
    @property
    def settings(self) -> dict[str, float]: ...
    @property
    def integral(self) -> float: ...
    def step(self, setpoint: float, y: float, ff: float = 0.0) -> tuple[float, str]: ...
    def bumpless(self, u_now: float, setpoint: float, y: float, ff: float = 0.0) -> bool: ...
    def reset(self) -> None: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Pid: ...

def fit_fopdt(ts: float, y: Sequence[float], du: float) -> tuple[float, float, float]: ...

# ---- controller -------------------------------------------------------------------------

CONTROLLER_PREVIEW_MAX: int

def controller_settings(preset: str = "default", patch: str | None = None) -> str:
    """A preset's controller settings merged with a JSON patch, validated, as JSON."""

def predict_record(
    model_json: str,
    strain: NDArray[np.float64],
    resistance_ohm: NDArray[np.float64],
    valid: NDArray[np.bool_],
    command_a: NDArray[np.float64],
    n: int,
    settings_json: str | None = None,
    preset: str = "default",
) -> dict[str, Any]:
    """The predictions of a recorded run (`smactl predict`): `open_loop`, `model`,
    `one_step`, `n_step`, `temperature_c` (float arrays) and `lost`, `reset` (bool arrays),
    one element per period. Settings: `correction.mode` (`"bias"` | `"trend"`),
    `correction.accel`, `noise_samples`, `noise_var0`, `gate`, `lost_window`, `lost_ratio`."""

def trend_filter(
    y: NDArray[np.float64],
    model_prior: NDArray[np.float64],
    model_next: NDArray[np.float64],
    settings_json: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The trend output correction alone: per sample the one-step prediction made before
    `y[k]`, and the noise variance estimate after it (tests' cross-check)."""

@final
class Controller:
    """One actuator's whole control step: thermal estimate, ANPM, LM MPC or PID, safety."""

    def __new__(
        cls, model_json: str, settings_json: str | None = None, preset: str = "default"
    ) -> Controller: ...
    def step(
        self,
        strain: float,
        setpoint: float,
        resistance_ohm: float = ...,
        valid: bool = True,
        open_loop_a: float = ...,
        preview: Sequence[float] | None = None,
        latency_s: float = ...,
    ) -> dict[str, Any]: ...
    mode: str
    #: A cap on the command (None: none), A: the output ramp after a cleared fault.
    current_cap_a: float | None
    def reset(self, t0: float | None = None) -> None: ...
    @property
    def temperature_c(self) -> float: ...
    def settings_json(self) -> str: ...
    def set_pid_gains(self, gains_json: str) -> dict[str, float]:
        """New PID gains (JSON: any of kp, ti, td, n_filter, tt), bumpless in `pid` mode; the
        PID settings now in force. Refused gains (`InvalidInputError`) change nothing."""
    def pid_settings(self) -> dict[str, float]: ...
    def snapshot(self) -> str: ...
    def restore(self, text: str) -> None: ...

@final
class ControllerBank:
    """Several actuators stepped in one call with the GIL released."""

    def __new__(
        cls,
        models: Sequence[str],
        settings: Sequence[str | None] | None = None,
        preset: str = "default",
    ) -> ControllerBank: ...
    def __len__(self) -> int: ...
    def step(
        self,
        strain: NDArray[np.float64],
        setpoint: NDArray[np.float64],
        resistance_ohm: NDArray[np.float64],
        valid: NDArray[np.bool_],
        open_loop_a: NDArray[np.float64],
        preview: NDArray[np.float64] | None = None,
        latency_s: NDArray[np.float64] | None = None,
    ) -> dict[str, Any]: ...
    def mode(self, i: int) -> str: ...
    def set_mode(self, i: int, mode: str) -> None: ...
    def reset(self, i: int, t0: float | None = None) -> None: ...
    def set_current_cap(self, i: int, cap: float | None = None) -> None: ...
    def replace(
        self, i: int, model_json: str, settings_json: str | None = None, preset: str = "default"
    ) -> None: ...
    def set_pid_gains(self, i: int, gains_json: str) -> dict[str, float]: ...
    def pid_settings(self, i: int) -> dict[str, float]: ...
    def snapshot(self, i: int) -> str: ...
    def restore(self, i: int, text: str) -> None: ...

# ---- train ------------------------------------------------------------------------------

def train_curve(
    t: Sequence[float],
    y: Sequence[float],
    settings: dict[str, float | int] | None = None,
) -> dict[str, float | int | list[float] | dict[str, float]]:
    """LM fit of one FOR-curve network; keys: weights, rms, iterations, start, start_rms,
    scaled_weights, scaling (t_center, t_scale, y_center, y_scale)."""

def train_default_settings() -> dict[str, float | int]: ...

# ---- model ------------------------------------------------------------------------------

MODEL_VERSION: int

@final
class Model:
    """A validated model file (SPEC section 4)."""

    @staticmethod
    def from_json(text: str) -> Model: ...
    def to_json(self) -> str: ...
    @property
    def thermal(self) -> ThermalParams: ...
    def npm(self, t0: float | None = None) -> Npm: ...
    @property
    def shape(self) -> tuple[int, int]: ...

# ---- plant ------------------------------------------------------------------------------

@final
class Plant:
    """The simulated SMA wire (SPEC section 3); deterministic given its seed."""

    TUBE_REMOVED_FACTOR: float
    TUBE_REMOVED_FLUCTUATION: float
    MAX_STEP_S: float
    def __new__(
        cls,
        params: Mapping[str, float] | None = None,
        seed: int = 0,
        preset: str = "flexinol_90c",
    ) -> Plant: ...
    @staticmethod
    def presets(family: str | None = None) -> list[str]: ...
    @staticmethod
    def preset_params(name: str) -> dict[str, float]: ...
    def params(self) -> dict[str, float]: ...
    def step(
        self, current_a: float, dt: float, input: str = "current", supply_v: float = 0.0
    ) -> dict[str, float | bool]:
        """One step at input `current_a` of the drive `input` (A, V, a duty of `supply_v`, W)."""
    def run(
        self,
        currents: Sequence[float] | NDArray[np.float64],
        dt: float,
        input: str = "current",
        supply_v: float = 0.0,
    ) -> dict[str, NDArray[Any]]: ...
    def snapshot(self) -> str: ...
    def restore(self, text: str) -> None: ...
    @staticmethod
    def from_snapshot(text: str) -> Plant: ...
    def copy(self) -> Plant: ...
    def schedule_cooling(self, t: float, factor: float, fluctuation_rms: float = 0.0) -> None: ...
    def schedule_load(self, t: float, delta_n: float) -> None: ...
    def set_cooling(self, factor: float, fluctuation_rms: float = 0.0) -> None: ...
    def add_load(self, delta_n: float) -> None: ...
    def events(self) -> list[tuple[float, str, float, float]]: ...
    @property
    def t(self) -> float: ...
    @property
    def temperature_c(self) -> float: ...
    @property
    def xi(self) -> float: ...
    @property
    def strain_true(self) -> float: ...
    @property
    def spring_force_n(self) -> float: ...
    @property
    def cooling_factor(self) -> float: ...
    @property
    def memory_loops(self) -> int: ...
    @property
    def family(self) -> str: ...
    @property
    def grain_count(self) -> int: ...

# ---- sensing ----------------------------------------------------------------------------

@final
class BridgeParams:
    """One half bridge and its amplifier, (3.6). Defaults: the thesis (G = 176, GF = 3.56)."""

    def __new__(
        cls,
        excitation_v: float = 5.0,
        r1_over_r2: float = 1.0,
        amp_gain: float = 176.0,
        gauge_factor: float = 3.56,
    ) -> BridgeParams: ...
    @staticmethod
    def thesis() -> BridgeParams: ...
    @property
    def excitation_v(self) -> float: ...
    @property
    def r1_over_r2(self) -> float: ...
    @property
    def amp_gain(self) -> float: ...
    @property
    def gauge_factor(self) -> float: ...
    def volts_per_strain(self) -> float: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> BridgeParams: ...

def bridge_to_strain(params: BridgeParams, v_out: float) -> float: ...
def strain_to_bridge(params: BridgeParams, strain: float) -> float: ...
def section_strain(force_n: float, lever_m: float, ei_n_m2: float, radius_m: float) -> float: ...
def force_from_sections(
    eps1: float, eps2: float, ei_n_m2: float, radius_m: float, l_y_m: float
) -> float: ...
def tube_flexural_rigidity(
    youngs_modulus_pa: float, outer_diameter_m: float, wall_m: float
) -> float: ...
def sensing_model_matrix(
    bridges: Sequence[BridgeParams],
    ei_n_m2: float,
    radius_m: float,
    l_y_m: float,
    theta_x_rad: float,
    theta_y_rad: float,
) -> NDArray[np.float64]: ...

@final
class Calibration:
    """[Fx, Fy] = T (V - offsets), (3.11); T of shape (2, 4), offsets of shape (4,)."""

    def __new__(cls, t: ArrayLike, offsets: ArrayLike) -> Calibration: ...
    @property
    def t(self) -> NDArray[np.float64]: ...
    @property
    def offsets(self) -> NDArray[np.float64]: ...
    def apply(self, volts: ArrayLike) -> tuple[float, float]: ...
    def apply_compensated(self, volts: ArrayLike, drift: ArrayLike) -> tuple[float, float]: ...
    def apply_batch(self, volts: ArrayLike) -> NDArray[np.float64]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> Calibration: ...

@final
class LowPass:
    """First-order RC low-pass discretised exactly for a held input."""

    def __new__(cls, cutoff_hz: float, dt_s: float, y0: float = 0.0) -> LowPass: ...
    @property
    def coefficient(self) -> float: ...
    @property
    def output(self) -> float: ...
    def reset(self, y: float) -> None: ...
    def step(self, x: float) -> float: ...
    def filter(self, x: ArrayLike) -> NDArray[np.float64]: ...

@final
class DriftModel:
    """Warm-up drift: two thermal states (time constants tau_s) times gains (4, 2), volts."""

    def __new__(cls, tau_s: ArrayLike, gains_v: ArrayLike) -> DriftModel: ...
    @property
    def tau_s(self) -> tuple[float, float]: ...
    @property
    def gains_v(self) -> NDArray[np.float64]: ...
    def warmup(self, t_on_s: ArrayLike) -> NDArray[np.float64]: ...
    def simulate(
        self, dt_s: float, power: ArrayLike, x0: tuple[float, float] = (0.0, 0.0)
    ) -> tuple[NDArray[np.float64], tuple[float, float]]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> DriftModel: ...

@final
class SensorChain:
    """Per-sample chain of one shaft: volts -> strains (3.6) and forces (3.11), drift removed."""

    def __new__(
        cls,
        bridges: Sequence[BridgeParams],
        calibration: Calibration,
        drift: DriftModel | None = None,
        drift_at_offsets: tuple[float, float] = (0.0, 0.0),
        state: tuple[float, float] = (0.0, 0.0),
    ) -> SensorChain: ...
    @property
    def state(self) -> tuple[float, float]: ...
    @property
    def drift_compensated(self) -> bool: ...
    def drift_volts(self) -> NDArray[np.float64]: ...
    def step(
        self, volts: ArrayLike, dt_s: float, power: float = 1.0
    ) -> tuple[float, float, list[float], bool]: ...
    def step_batch(
        self, volts: ArrayLike, dt_s: float, power: float = 1.0
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...

#: The per-period record, one dict per field (name, type, unit, nullable, topic, source,
#: replayed, doc); see `smactl.record`.
RECORD_FIELDS: tuple[dict[str, str | bool], ...]
