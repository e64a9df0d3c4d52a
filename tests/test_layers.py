"""The package's import layers (pyproject `[tool.importlinter]`): a lower layer never imports an
upper one, every top-level module is in some layer, and the documented import paths work."""

from __future__ import annotations

import contextlib
import importlib
import io
import pkgutil
import re
import tomllib
from pathlib import Path

import pytest
from importlinter.cli import lint_imports

import smactl

PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"


def _layers() -> list[str]:
    config = tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]
    # The package's layers; the other layers contracts order modules inside one package.
    (contract,) = [
        c for c in config["contracts"] if c["type"] == "layers" and "containers" not in c
    ]
    return contract["layers"]


def test_lower_layers_never_import_upper_ones() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = lint_imports(config_filename=str(PYPROJECT), no_cache=True, no_logo=True)
    assert code == 0, out.getvalue()


def test_every_top_level_module_is_in_a_layer() -> None:
    listed = {name for layer in _layers() for name in re.split(r"\s*[|:]\s*", layer)}
    found = {
        f"smactl.{m.name}"
        for m in pkgutil.iter_modules(smactl.__path__)
        if m.name not in {"_core", "__main__"}
    }
    assert found - listed == set(), "add these modules to a layer in pyproject.toml"
    assert listed - found == set(), "these layers name no module"


@pytest.mark.parametrize(
    ("module", "names"),
    [
        ("smactl.daq.base", ["DaqBackend", "Sample", "ActuatorSample", "BridgeSample", "DaqError"]),
        ("smactl.control", ["ControlClient", "RefusedError", "ControlError"]),
        ("smactl.identify", ["identify", "fit_from_log", "IdentifySettings", "protocol"]),
        ("smactl.daq.sim", ["PlantConfig", "SimBackend"]),
        ("smactl.sensing", ["run_sensing_demo"]),
        ("smactl.sensing.cli", ["main"]),
        ("smactl.cli", ["main"]),
    ],
)
def test_documented_imports_work(module: str, names: list[str]) -> None:
    mod = importlib.import_module(module)
    for name in names:
        assert getattr(mod, name) is not None, f"{module}.{name}"
