"""Backend name resolution: built-ins, `module:Class` plugins, and the errors naming what failed."""

import math
import sys
import textwrap
from collections.abc import Mapping, Sequence

import pytest
from pydantic import BaseModel, ConfigDict

from smactl.daq.base import ActuatorSample, DaqBackend, Sample
from smactl.daq.plugins import (
    PluginError,
    check_backend_class,
    create_backend,
    resolve_backend,
    validate_options,
)


class ToyBackend:
    """A simulated first-order 'wire': strain follows current with a lag. A real plugin."""

    hardware = False

    class Options(BaseModel):
        model_config = ConfigDict(extra="forbid")
        gain: float = 0.1
        tau_s: float = 0.5

    def __init__(self, gain: float = 0.1, tau_s: float = 0.5) -> None:
        self.gain, self.tau_s = gain, tau_s
        self.t = 0.0
        self.strain: dict[str, float] = {}
        self.current: dict[str, float] = {}

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        self.strain = dict.fromkeys(actuators, 0.0)
        self.current = dict.fromkeys(actuators, 0.0)

    def read(self) -> Sample:
        return Sample(
            t=self.t,
            actuators={
                n: ActuatorSample(t=self.t, strain=s, current_a=self.current[n])
                for n, s in self.strain.items()
            },
        )

    def command(self, currents: Mapping[str, float]) -> None:
        self.current.update(currents)

    def advance(self, dt: float) -> None:
        a = math.exp(-dt / self.tau_s)
        for n in self.strain:
            target = self.gain * self.current[n]
            self.strain[n] = target + (self.strain[n] - target) * a
        self.t += dt

    def close(self) -> None:
        self.current = dict.fromkeys(self.current, 0.0)


class NoRead:
    hardware = True

    def open(self, actuators, sensors=()): ...
    def command(self, currents): ...
    def advance(self, dt): ...
    def close(self): ...


class BadSignature(ToyBackend):
    def command(self) -> None:  # the daemon passes the currents
        pass


class NotABool(ToyBackend):
    hardware = "yes"


class Outer:
    class Inner(ToyBackend):
        pass


def test_plugin_in_a_test_module_resolves_and_runs():
    cls = resolve_backend(f"{__name__}:ToyBackend")
    assert cls is ToyBackend
    b = create_backend(f"{__name__}:ToyBackend", {"gain": 0.05})
    assert isinstance(b, DaqBackend) and b.hardware is False
    b.open(["w"])
    b.command({"w": 0.4})
    for _ in range(100):
        b.advance(0.03)
    s = b.read()
    assert s.t == pytest.approx(3.0)
    assert s.actuators["w"].strain == pytest.approx(0.02 * (1 - math.exp(-6.0)))


def test_nested_qualname():
    assert resolve_backend(f"{__name__}:Outer.Inner") is Outer.Inner


def test_plugin_from_a_file_on_sys_path(tmp_path, monkeypatch):
    (tmp_path / "labrig").mkdir()
    (tmp_path / "labrig" / "__init__.py").write_text("")
    (tmp_path / "labrig" / "daq.py").write_text(
        textwrap.dedent(
            """
            from smactl.daq.base import Sample

            class Rig:
                def __init__(self, port="/dev/null"):
                    self.hardware = True  # set per instance: also fine
                    self.port = port
                def open(self, actuators, sensors=()): self.names = list(actuators)
                def read(self): return Sample(t=0.0, actuators={})
                def command(self, currents): pass
                def advance(self, dt): pass
                def close(self): pass
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    b = create_backend("labrig.daq:Rig", {"port": "/dev/ttyUSB0"})
    assert b.hardware is True and b.port == "/dev/ttyUSB0"
    sys.modules.pop("labrig.daq", None)
    sys.modules.pop("labrig", None)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        (
            "nope",
            "unknown backend 'nope': use one of sim, can, replay, fault, camera or 'module:Class'",
        ),
        (
            "no_such_module_xyz:Cls",
            "cannot import module 'no_such_module_xyz': ModuleNotFoundError",
        ),
        (f"{__name__}:Missing", f"module '{__name__}' has no attribute 'Missing'"),
        (f"{__name__}:pytest", "is a module, not a class"),
        (f"{__name__}:NoRead", "does not implement DaqBackend: missing method(s) read"),
        (f"{__name__}:BadSignature", "command(self) -> None does not accept the 1 argument(s)"),
        ("math:", "expected 'module:Class'"),
    ],
)
def test_resolution_errors_name_what_failed(name, message):
    with pytest.raises(PluginError) as info:
        resolve_backend(name)
    assert message in str(info.value)


def test_import_time_error_of_user_code_is_reported(tmp_path, monkeypatch):
    (tmp_path / "broken_plugin_mod.py").write_text("raise RuntimeError('no license key')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(PluginError, match="RuntimeError: no license key"):
        resolve_backend("broken_plugin_mod:X")


def test_instance_checks_and_options():
    with pytest.raises(PluginError, match="'hardware' must be a bool"):
        create_backend(f"{__name__}:NotABool")
    with pytest.raises(PluginError, match=r"daq\.options\.gian = 1: unknown key"):
        create_backend(f"{__name__}:ToyBackend", {"gian": 1})
    problems = validate_options(ToyBackend, {"gain": "high"})
    assert [p.key for p in problems] == ["daq.options.gain"]
    assert validate_options(NoRead, {"anything": 1}) == []  # no Options model: the ctor decides


def test_constructor_failure_is_wrapped():
    class Picky(ToyBackend):
        def __init__(self) -> None:
            raise OSError("device /dev/foo busy")

    sys.modules[__name__].Picky = Picky  # make it importable by name
    try:
        with pytest.raises(PluginError, match="OSError: device /dev/foo busy"):
            create_backend(f"{__name__}:Picky")
    finally:
        del sys.modules[__name__].Picky


def test_builtins_resolve_lazily():
    assert resolve_backend("can").__name__ == "CanBackend"
    # `sim` and `replay` are written elsewhere; until they exist the error says so clearly.
    for name in ("sim", "replay"):
        try:
            cls = resolve_backend(name)
        except PluginError as err:
            assert f"built-in backend {name!r} is not available" in str(err)
        else:
            check_backend_class(cls)
