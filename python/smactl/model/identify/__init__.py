"""Identification (SPEC section 4, thesis section 2.7.1): first-order reversal (FOR) curves from
current sweeps, one network per curve, fitted into a model file. `smactl.identify` is its
documented name; every name below is re-exported here, from the module that does one part:

- `errors`: `IdentifyError`, which every part raises.
- `schedule`: the settings (`IdentifySettings`) and the protocol's currents, phase by phase
  (`protocol`), the latent-heat check's steps among them.
- `thermal`: the thermal parameters (`thermal_for_wire`, `thermal_for_plant`,
  `thermal_for_backend`, ...), the current
  range carried to a wire (`current_range`), the temperature estimate (`estimate_temperatures`).
- `logfile`: what the log holds (experiment, topics and schemas, the `identify.json`
  attachment) and a new one opened for writing, losslessly (`open_log`).
- `data`: a run's data (`IdentificationData`, `Marker`) and reading it back from its log
  (`read_identification_log`).
- `curves`: the run cut into its FOR curves (`extract_curves`) on the fit's temperatures
  (`fit_temperatures`), and the wire's direction (`wire_direction`, `monotone_strain`).
- `openloop`: predicting in open loop as the controller does: the check's score (`check_rms`),
  the NPM alone (`npm_predict`), a validation run (`random_currents`, `open_loop_run`).
- `fitting`: the networks and the model (`fit`, `fit_from_log`), the latent-heat search, the
  built-in model, the model's curve table.
- `records`, `branches`, `fromrecords`: fitting from any recordings (imported records, runs):
  their first-order branches, the curves the data lack derived from the major branches, the
  thermal time constant from the strain (`fit_records`).
- `thermalfit`: the thermal parameters from a measured temperature (`fit_thermal`), and the
  check that a model's temperature estimate can move (`check_estimate_moves`).
- `run`: the protocol run on a backend (`run_identification`), recorded and fitted
  (`identify`), on a simulated wire (`identify_simulated`).

Each imports only the ones listed before it (`logfile` and `thermal`, `curves` and `openloop`
not each other): the second layers contract of pyproject's `[tool.importlinter]`.
The command line is `smactl.cli.commands.identify`.
"""

from smactl.config.models import default_model_path
from smactl.model.identify.curves import (
    CurveData,
    extract_curves,
    fit_temperatures,
    monotone_strain,
    wire_direction,
)
from smactl.model.identify.data import (
    IdentificationData,
    Marker,
    is_identification_log,
    read_identification_log,
)
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.fitting import (
    LATENT_CANDIDATES,
    curve_table,
    fit,
    fit_curve,
    fit_from_log,
    load_default_model,
    train_settings,
)
from smactl.model.identify.logfile import (
    ATTACHMENT,
    ATTACHMENT_FORMAT,
    ATTACHMENT_VERSION,
    EXPERIMENT,
    MARKER_SCHEMA,
    STATE_SCHEMA,
    LogFn,
    marker_topic,
    settings_attachment,
    state_topic,
)
from smactl.model.identify.openloop import (
    CHECK_SETTINGS,
    OPEN_LOOP_SETTINGS,
    OpenLoopRun,
    check_rms,
    check_rows,
    npm_predict,
    open_loop_run,
    random_currents,
)
from smactl.model.identify.run import (
    Identification,
    identify,
    identify_simulated,
    run_identification,
)
from smactl.model.identify.schedule import (
    CHECK_RATE_A_PER_S,
    CHECK_STEPS,
    MAX_CURRENT_A,
    PHASES,
    THESIS_RANGE_A,
    Block,
    IdentifySettings,
    protocol,
)
from smactl.model.identify.thermal import (
    FLEXINOL_LATENT_HEAT_J_PER_G,
    LATENT_SMOOTHING_S,
    current_range,
    estimate_temperatures,
    strain_span,
    thermal_for_backend,
    thermal_for_plant,
    thermal_for_wire,
    thermal_from_json,
    with_latent_heat,
)

__all__ = [
    "ATTACHMENT",
    "ATTACHMENT_FORMAT",
    "ATTACHMENT_VERSION",
    "CHECK_RATE_A_PER_S",
    "CHECK_SETTINGS",
    "CHECK_STEPS",
    "EXPERIMENT",
    "FLEXINOL_LATENT_HEAT_J_PER_G",
    "LATENT_CANDIDATES",
    "LATENT_SMOOTHING_S",
    "MARKER_SCHEMA",
    "MAX_CURRENT_A",
    "OPEN_LOOP_SETTINGS",
    "PHASES",
    "STATE_SCHEMA",
    "THESIS_RANGE_A",
    "Block",
    "CurveData",
    "Identification",
    "IdentificationData",
    "IdentifyError",
    "IdentifySettings",
    "LogFn",
    "Marker",
    "OpenLoopRun",
    "check_rms",
    "check_rows",
    "current_range",
    "curve_table",
    "default_model_path",
    "estimate_temperatures",
    "extract_curves",
    "fit",
    "fit_curve",
    "fit_from_log",
    "fit_temperatures",
    "identify",
    "identify_simulated",
    "is_identification_log",
    "load_default_model",
    "marker_topic",
    "monotone_strain",
    "npm_predict",
    "open_loop_run",
    "protocol",
    "random_currents",
    "read_identification_log",
    "run_identification",
    "settings_attachment",
    "state_topic",
    "strain_span",
    "thermal_for_backend",
    "thermal_for_plant",
    "thermal_for_wire",
    "thermal_from_json",
    "train_settings",
    "wire_direction",
    "with_latent_heat",
]
