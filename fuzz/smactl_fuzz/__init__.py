"""smactl's fuzzers (run by hand with `fuzz/run.py`, a short seeded subset in
`tests/test_fuzz_smoke.py`): one module per target, each a `Target` of `harness`.

- `protocol`: the control socket's request decoder and validator, on bytes and mutated
  requests;
- `daemon`: the same requests against a real `smactl run` on the sim;
- `config`: the TOML config loader and `smactl config check`;
- `model`: the model file loader and the core's model JSON;
- `trajectory`: the `traj file` reader, on arbitrary bytes and CSV-ish text;
- `dbc`: CAN frame decoding (CRC, DBC) and the can backend on a virtual bus;
- `importing`: `smactl import`, a mapping file and the CSV it names;
- `camera`: a camera calibration file, and a marker tracker on it measuring a frame.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

#: The tests' helpers (a model file, the daemon as a subprocess, its log) are the fuzzers' too.
TESTS = Path(__file__).resolve().parents[2] / "tests"
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

from smactl_fuzz.harness import Target  # noqa: E402  (after the path is set)

#: Every target, in the order `run.py --target all` runs them.
NAMES = ("protocol", "config", "model", "trajectory", "dbc", "importing", "camera", "daemon")


def target(name: str) -> Target:
    """The target `name` (its module imported only now: the daemon's pulls in the tests'
    helpers, the dbc's python-can)."""
    module = importlib.import_module(f"smactl_fuzz.{name}")
    made: Target = module.target()
    return made
