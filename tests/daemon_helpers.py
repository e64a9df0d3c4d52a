"""The daemon tests' helpers (shared by `test_daemon_e2e`, `test_daemon_can`,
`test_daemon_sensors`, `test_daemon_plugins`, `test_daemon_unit`, `test_daq_replay`): a model
file, a daemon config, the daemon as a subprocess and a `NOTIFY_SOCKET` listener. Their fixtures
(`model_file`, `sockdir`) are in `conftest.py`; the checks of a daemon's log in `daemon_logs`."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from smactl import _core
from smactl.control import ControlClient, ControlError

from fixtures import synthetic_tables

TESTS = Path(__file__).resolve().parent
PYTHON = sys.executable


def smactl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """One real `smactl ARGS` (the CLI in a subprocess), its output captured as text."""
    return subprocess.run(
        [PYTHON, "-m", "smactl.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def write_model(path: Path) -> Path:
    """A model file from the synthetic NPM tables of `fixtures` and the thesis's wire."""
    tab = synthetic_tables()

    def curves(levels: list[float], weights: list[list[float]]) -> list[dict[str, Any]]:
        return [
            {"level_c": lv, "weights": w, "rms": 1e-4, "samples": 100}
            for lv, w in zip(levels, weights, strict=True)
        ]

    doc = {
        "format": "smactl-model",
        "version": _core.MODEL_VERSION,
        "thermal": json.loads(_core.ThermalParams.thesis().to_json()),
        "foa": {"curves": curves(tab["foa_levels"], tab["foa_weights"])},
        "fod": {"curves": curves(tab["fod_levels"], tab["fod_weights"])},
        "provenance": {"source": "tests/fixtures.py synthetic_tables"},
    }
    path.write_text(json.dumps(doc, indent=1))
    _core.Model.from_json(path.read_text())  # it must be a valid model file
    return path


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str | Path):
        return json.dumps(str(value))
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def make_config(
    path: Path,
    *,
    socket_path: Path,
    log_dir: Path,
    actuators: Sequence[Mapping[str, Any]],
    sensors: Sequence[Mapping[str, Any]] = (),
    backend: str = "sim",
    options: Mapping[str, Any] | None = None,
    **daemon: Any,
) -> Path:
    """Write a daemon config (TOML) and return its path."""
    lines = ["[daemon]", f"socket = {_toml(socket_path)}", f"log_dir = {_toml(log_dir)}"]
    lines += [f"{k} = {_toml(v)}" for k, v in daemon.items()]
    lines += ["", "[daq]", f"backend = {_toml(backend)}", "[daq.options]"]
    lines += [f"{k} = {_toml(v)}" for k, v in (options or {}).items()]
    for a in actuators:
        lines += ["", "[[actuator]]"]
        tables = {k: v for k, v in a.items() if isinstance(v, Mapping)}
        lines += [f"{k} = {_toml(v)}" for k, v in a.items() if k not in tables]
        for name, table in tables.items():
            lines += [f"[actuator.{name}]"] + [f"{k} = {_toml(v)}" for k, v in table.items()]
    for s in sensors:
        lines += ["", "[[sensor]]"] + [f"{k} = {_toml(v)}" for k, v in s.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


class DaemonProc:
    """`smactl run --config FILE` as a subprocess (or `argv` instead of the CLI)."""

    def __init__(
        self,
        config: Path,
        socket_path: Path,
        *,
        env: Mapping[str, str] | None = None,
        argv: Sequence[str] | None = None,
    ) -> None:
        self.config, self.socket = config, socket_path
        full_env = dict(os.environ)
        full_env["PYTHONPATH"] = os.pathsep.join(
            [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
        full_env.pop("NOTIFY_SOCKET", None)
        full_env.update(env or {})
        cmd = list(argv) if argv else [PYTHON, "-m", "smactl.cli", "run", "--config", str(config)]
        self.proc = subprocess.Popen(
            cmd,
            env=full_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.stderr = ""
        self.stop_sent = math.nan

    def wait_ready(self, timeout: float = 60.0) -> dict[str, Any]:
        """Wait until the daemon answers `status` with a snapshot; return it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                out, err = self.proc.communicate()
                raise AssertionError(f"daemon exited with {self.proc.returncode}: {err}{out}")
            if self.socket.exists():
                with contextlib.suppress(ControlError):
                    st = self.status()
                    if st is not None:
                        return st
            time.sleep(0.05)
        raise AssertionError("daemon not ready in time")

    def status(self) -> dict[str, Any] | None:
        with ControlClient(self.socket, timeout=5.0) as c:
            return c.status()["status"]

    def wait_until(self, t: float, timeout: float = 60.0) -> dict[str, Any]:
        """Wait until the daemon's loop time reaches `t`; return that status."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            st = self.status()
            if st is not None and st["t"] >= t:
                return st
            time.sleep(0.05)
        raise AssertionError(f"loop time {t} not reached")

    def cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        """One real `smactl ...` client call against this daemon's socket."""
        return smactl(*args, "--socket", str(self.socket))

    def send(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        if sig and self.proc.poll() is None:
            self.stop_sent = time.time()
            self.proc.send_signal(sig)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
            raise AssertionError(f"daemon did not stop: {err}") from None
        self.stderr = err + out
        return self.proc.returncode

    def wait(self, timeout: float = 60.0) -> int:
        """Wait for the daemon to exit by itself; its exit code."""
        return self.stop(sig=0, timeout=timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


class NotifyListener:
    """A real `NOTIFY_SOCKET`: a datagram socket; every datagram kept with its arrival time."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.messages.append((time.monotonic(), data.decode()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def lines(self) -> list[str]:
        return [m for _, m in self.messages]

    def wait_for(self, text: str, timeout: float = 30.0, after: int = 0) -> int:
        """Index of the first datagram (from `after`) containing `text`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, (_, m) in enumerate(self.messages[after:], after):
                if text in m:
                    return i
            time.sleep(0.02)
        raise AssertionError(f"no datagram with {text!r}: {self.lines()}")


def sim_actuator(model: Path, **kw: Any) -> dict[str, Any]:
    a = {"name": "wire1", "model": model, "mode": "pid", "setpoint": 0.03}
    a.update(kw)
    return a


THIN = {"default": {"preset": "flexinol_90c_thin"}, "seed": 7}


def thin_config(
    path: Path, sock: Path, log_dir: Path, actuator: Mapping[str, Any], **daemon: Any
) -> Path:
    """`make_config` of one actuator on the sim backend's thin wire (`THIN`)."""
    return make_config(
        path, socket_path=sock, log_dir=log_dir, actuators=[actuator], options=THIN, **daemon
    )
