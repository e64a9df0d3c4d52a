"""The soak (issue 17, must 9): `smactl run` as a real subprocess on the simulated wire in real
time, driven for a while with random setpoints, trajectories and modes through the socket,
SIGHUP reloads (good ones with small changes, bad ones that must be refused with the old config
kept) and injected faults, each of which must be answered: the fault in `status` and on
`/events` within its detection time, the actuator at zero current, `smactl clear` refused while
the fault lasts and accepted after. The daemon's RSS is sampled throughout; at the end its log is
read back and every message validated.

`run_soak(SoakSettings(...))` returns the summary (a dict, also written as `summary.json`);
`plot` draws RSS and period over time. The script is `benches/soak.py` (an hour, by hand), the
short seeded run in CI is `tests/test_soak.py`.

Faults are injected through `FaultInjector`, the one place that knows how: today the soak's own
control-file plugin `soak_daq:Faulty`. The product `fault` backend (`[daq] backend = "fault"`,
`[daq.options] inner = "sim"`, its faults scheduled in `[[daq.options.faults]]`) replaces it
there: `daq()` returns its table (the soak's fault plan as `faults`, with `start_s` and
`duration_s` in loop time), `begin`/`end` then wait for the plan's times instead of switching,
and `journal` reads the plan back.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from daemon_helpers import PYTHON, TESTS, make_config, write_model
from smactl.control import ControlClient, ControlError
from smactl.mcaplog import read_log, validate_log
from smactl.runner import FAULT_CODES
from soak_daq import JOURNAL, KINDS

ACTUATORS = ("wire1", "wire2")
STALE_S = 0.09  # [actuator] stale_timeout_s
FROZEN_S = 0.3  # [actuator] frozen_timeout_s
U_MAX_LIMIT = 0.55  # the largest u_max_a a reload sets
STRAIN_RANGE = (0.005, 0.04)  # setpoints drawn from here (inside strain_min..strain_max)
#: One `clear` in this many goes through the real CLI (the others through the socket).
CLI_EVERY = 5
#: Faults during which the loop's time is guessed (no sample read, or read late).
DAQ_DOWN = ("read_error", "slow", "repeat")
#: The actions between faults and their weights.
ACTIONS = {"set": 5, "traj": 3, "mode": 2, "reload": 2, "bad_reload": 1, "fault": 3}


@dataclass(frozen=True)
class SoakSettings:
    """What a soak runs: for how long (s of wall time), with which seed, where it writes."""

    out: Path
    duration_s: float = 3600.0
    seed: int = 0
    period_s: float = 0.03
    rss_every_s: float = 5.0
    #: Seconds between two actions (uniform in this range).
    gap_s: tuple[float, float] = (0.5, 2.0)
    kinds: tuple[str, ...] = tuple(KINDS)
    #: The actions and their weights (`ACTIONS` by default).
    actions: Mapping[str, int] = field(default_factory=lambda: dict(ACTIONS))
    #: Actions done first, in this order, before the random ones (a short run's coverage).
    first: tuple[str, ...] = ()


def detect_s(kind: str) -> float:
    """How long the daemon may take to see fault `kind` (s of loop time, before its period)."""
    return {"stale": STALE_S, "repeat": STALE_S, "frozen": FROZEN_S}.get(kind, 0.0)


# -- the fault injector: the one place that knows how a fault is made -------------------------


class FaultInjector:
    """Faults through `soak_daq:Faulty`'s control files (see the module doc for the product
    backend)."""

    def __init__(self, control_dir: Path) -> None:
        self.dir = control_dir
        self.dir.mkdir(parents=True, exist_ok=True)

    def daq(self, seed: int) -> tuple[str, dict[str, Any]]:
        """The `[daq]` backend and options."""
        sim = {"default": {"preset": "flexinol_90c_thin"}, "seed": seed}
        return "soak_daq:Faulty", {"control_dir": str(self.dir), **sim}

    def begin(self, kind: str, actuator: str) -> None:
        """Switch fault `kind` on for `actuator`."""
        (self.dir / kind).write_text(actuator)

    def end(self, kind: str) -> None:
        """Switch fault `kind` off."""
        (self.dir / kind).unlink(missing_ok=True)

    def journal(self) -> list[dict[str, Any]]:
        """Every switch the backend saw: kind, on, actuator, loop time `t`, `period` index."""
        path = self.dir / JOURNAL
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line]


# -- the daemon ---------------------------------------------------------------------------------


class SoakDaemon:
    """`smactl run --config FILE` as a subprocess, its stderr to a file, and its socket."""

    def __init__(self, config: Path, sock: Path, stderr: Path) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(TESTS), *filter(None, [env.get("PYTHONPATH")])])
        env.pop("NOTIFY_SOCKET", None)
        self.sock = sock
        self._err = open(stderr, "w")
        self.proc = subprocess.Popen(
            [PYTHON, "-m", "smactl.cli", "run", "--config", str(config)],
            env=env,
            stdout=self._err,
            stderr=self._err,
        )

    def status(self) -> dict[str, Any]:
        """The loop's last snapshot (raises `ControlError` when there is no answer)."""
        with ControlClient(self.sock, timeout=5.0) as c:
            st = c.status()["status"]
        if st is None:
            raise ControlError("no period yet")
        return dict(st)

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One request; its reply (accepted or refused)."""
        with ControlClient(self.sock, timeout=5.0) as c:
            return c.call({"cmd": cmd, **fields})

    def cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        """One real `smactl ...` against this daemon."""
        return subprocess.run(
            [PYTHON, "-m", "smactl.cli", *args, "--socket", str(self.sock)],
            capture_output=True,
            text=True,
            timeout=60,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_ready(self, timeout: float = 60.0) -> dict[str, Any]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not self.alive():
                raise RuntimeError(f"daemon exited with {self.proc.returncode} at start")
            try:
                return self.status()
            except ControlError:
                time.sleep(0.05)
        raise RuntimeError("daemon not ready in time")

    def stop(self) -> int:
        """SIGTERM and its exit code (SIGKILL after 30 s)."""
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        self._err.close()
        return code


def rss_kb(pid: int) -> int | None:
    """VmRSS of process `pid` (kB), or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    """Samples the daemon's RSS every `every_s` into `samples` (wall s since start, kB)."""

    def __init__(self, pid: int, every_s: float) -> None:
        super().__init__(daemon=True)
        self.pid, self.every_s = pid, every_s
        self.samples: list[tuple[float, int]] = []
        self._halt = threading.Event()
        self._t0 = time.monotonic()

    def run(self) -> None:
        while not self._halt.is_set():
            kb = rss_kb(self.pid)
            if kb is None:
                return
            self.samples.append((time.monotonic() - self._t0, kb))
            self._halt.wait(self.every_s)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)


# -- the config and its variants ----------------------------------------------------------------


@dataclass
class Files:
    """The soak's folder: config, model, socket, logs, state, fault controls."""

    root: Path
    sock: Path

    @property
    def config(self) -> Path:
        return self.root / "smactl.toml"

    @property
    def logs(self) -> Path:
        return self.root / "logs"


def write_config(
    files: Files, injector: FaultInjector, seed: int, period_s: float, **v: Any
) -> Any:
    """The soak's config with the variable values `v` (u_max_a, temp_max_c, socket_idle_s)."""
    backend, options = injector.daq(seed)
    model = files.root / "model.json"
    if not model.exists():
        write_model(model)
    acts = [
        {
            "name": name,
            "model": model,
            "mode": "pid",
            "setpoint": 0.02,
            "u_max_a": v.get("u_max_a", 0.5),
            "temp_max_c": v.get("temp_max_c", 120.0),
            "stale_timeout_s": STALE_S,
            "frozen_timeout_s": FROZEN_S,
        }
        for name in ACTUATORS
    ]
    return make_config(
        files.config,
        socket_path=files.sock,
        log_dir=files.logs,
        actuators=acts,
        backend=backend,
        options=options,
        period_s=period_s,
        state_dir=files.root / "state",
        socket_idle_s=v.get("socket_idle_s", 30),
    )


#: Bad configs, each from the good text: (what, how) -> the text to write.
BAD: dict[str, Callable[[str], str]] = {
    "u_max_a above 6.5 A": lambda t: t.replace("u_max_a = ", "u_max_a = 7.0 # ", 1),
    "period_s changed (needs a restart)": lambda t: t.replace("period_s = ", "period_s = 0.05 #"),
    "unknown key": lambda t: t.replace("[daemon]", "[daemon]\nbogus = 1", 1),
    "TOML syntax error": lambda t: t + "\n[[actuator\n",
    "missing model file": lambda t: t.replace("model.json", "no-such-model.json", 1),
    "duplicate actuator": lambda t: t.replace('name = "wire2"', 'name = "wire1"', 1),
}


# -- the soak -------------------------------------------------------------------------------------


@dataclass
class Counts:
    """What the driver did and saw."""

    requests: int = 0
    refused_requests: int = 0
    reloads_ok: int = 0
    reloads_refused: int = 0
    reload_mismatch: list[str] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    unplanned: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class Soak:
    """One soak run: the daemon, the injector and the random driver (`run`)."""

    def __init__(self, s: SoakSettings) -> None:
        self.s = s
        self.rng = random.Random(s.seed)
        s.out.mkdir(parents=True, exist_ok=True)
        # AF_UNIX paths are short: the socket in its own folder under /tmp.
        sockdir = Path(f"/tmp/smactl-soak-{os.getpid()}-{s.seed}")
        sockdir.mkdir(mode=0o700, exist_ok=True)
        self.sockdir = sockdir
        self.files = Files(s.out, sockdir / "s.sock")
        self.injector = FaultInjector(s.out / "ctl")
        self.values: dict[str, Any] = {}
        self.counts = Counts()
        self.modes = dict.fromkeys(ACTUATORS, "pid")
        self.clears = 0
        #: (loop t, period_us) of every period, from the log (for `plot`).
        self.periods: list[tuple[float, float]] = []

    # -- requests ------------------------------------------------------------------------------

    def _request(self, cmd: str, **fields: Any) -> bool:
        reply = self.d.request(cmd, **fields)
        self.counts.requests += 1
        if not reply.get("ok"):
            self.counts.refused_requests += 1
            self.counts.errors.append(f"{cmd} {fields} refused: {reply.get('reason')}")
        return bool(reply.get("ok"))

    def _drive(self, name: str) -> None:
        """Give `name` a reference in its mode (so that a fault latches)."""
        if self.modes[name] == "open-loop":
            self._request("set", actuator=name, current_a=round(self.rng.uniform(0.2, 0.4), 3))
        else:
            self._request("set", actuator=name, strain=round(self.rng.uniform(*STRAIN_RANGE), 4))

    def act_set(self) -> None:
        self._drive(self.rng.choice(ACTUATORS))

    def act_traj(self) -> None:
        name = self.rng.choice(ACTUATORS)
        if self.modes[name] == "open-loop":
            self._drive(name)
            return
        lo, hi = STRAIN_RANGE
        kind = self.rng.choice(["sine", "step", "ramp"])
        if kind == "sine":
            params = {"offset": 0.02, "amplitude": 0.01, "freq_hz": self.rng.uniform(0.05, 0.5)}
        elif kind == "step":
            levels = [round(self.rng.uniform(lo, hi), 4) for _ in range(3)]
            params = {"levels": levels, "dwell_s": self.rng.uniform(0.5, 3.0)}
        else:
            params = {"start": round(self.rng.uniform(lo, hi), 4), "end": 0.02, "duration_s": 5.0}
        self._request("traj", actuator=name, kind=kind, **params)

    def act_mode(self) -> None:
        name = self.rng.choice(ACTUATORS)
        mode = self.rng.choice(["mpc", "pid", "open-loop"])
        if self._request("mode", actuator=name, mode=mode):
            self.modes[name] = mode
            self._drive(name)

    def _reload(self, expect_ok: bool, what: str) -> None:
        before = self.d.status()["reload"]["count"]
        self.d.proc.send_signal(signal.SIGHUP)
        info = self._wait(lambda st: st["reload"]["count"] > before, 20.0)["reload"]
        kept = "old config kept" in str(info["message"])
        if bool(info["ok"]) == expect_ok and kept != expect_ok:
            if expect_ok:
                self.counts.reloads_ok += 1
            else:
                self.counts.reloads_refused += 1
        else:
            self.counts.reload_mismatch.append(f"{what}: {info['message']}")

    def act_reload(self) -> None:
        """A good config with small changes: limits, a temperature, the socket's idle time."""
        self.values = {
            "u_max_a": round(self.rng.uniform(0.45, U_MAX_LIMIT), 3),
            "temp_max_c": round(self.rng.uniform(110.0, 120.0), 1),
            "socket_idle_s": self.rng.randint(20, 60),
        }
        self._write_good()
        self._reload(True, f"good {self.values}")

    def act_bad_reload(self) -> None:
        """A bad config: refused, the old one kept (and the good file put back)."""
        what, bad = self.rng.choice(sorted(BAD.items()))
        good = self.files.config.read_text()
        self.files.config.write_text(bad(good))
        try:
            self._reload(False, what)
        finally:
            self.files.config.write_text(good)

    def _write_good(self) -> None:
        write_config(self.files, self.injector, self.s.seed, self.s.period_s, **self.values)

    def _wait(self, ok: Callable[[dict[str, Any]], bool], timeout: float) -> dict[str, Any]:
        end = time.monotonic() + timeout
        while True:
            st = self.d.status()
            if ok(st):
                return st
            if time.monotonic() > end:
                raise TimeoutError(f"status never became as expected: {json.dumps(st)[:2000]}")
            time.sleep(0.03)

    # -- faults --------------------------------------------------------------------------------

    def act_fault(self) -> None:
        kind = self.rng.choice(self.s.kinds)
        code, every = KINDS[kind]
        target = self.rng.choice(ACTUATORS)
        hit = list(ACTUATORS) if every else [target]
        self._recover()
        for name in ACTUATORS:  # every actuator driven and healthy: a fault must latch
            if self.d.status()["actuators"][name]["idle"]:
                self._drive(name)
        self._wait(lambda st: all(_running(st["actuators"][n]) for n in ACTUATORS), 10.0)
        time.sleep(3 * self.s.period_s)  # driven on a good reading: armed
        ep: dict[str, Any] = {"kind": kind, "code": code, "actuators": hit, "problems": []}
        self.counts.episodes.append(ep)
        self.injector.begin(kind, target)
        try:
            self._fault_seen(ep, hit)
            time.sleep(self.rng.uniform(0.2, 1.5))
            ok, msg = self.clear(hit[0], "soak: too soon")
            ep["clear_refused"] = not ok and "still present" in msg
            if not ep["clear_refused"]:
                ep["problems"].append(f"clear during the fault: {msg}")
        finally:
            self.injector.end(kind)
        ep["cleared"] = all(self._clear(name, ep) for name in hit)
        ep["answered"] = not ep["problems"]

    def _recover(self) -> None:
        """A fault nobody injected (the machine's load can stall the loop past a staleness
        limit): recorded as unplanned, cleared like any other."""
        for name, a in self.d.status()["actuators"].items():
            if a["latch"] is not None:
                ep = {"kind": "unplanned", "problems": []}
                self.counts.unplanned.append({"actuator": name, **a["latch"]})
                if not self._clear(name, ep):
                    self.counts.errors.append(f"unplanned latch on {name}: {ep['problems']}")

    def _fault_seen(self, ep: dict[str, Any], hit: list[str]) -> None:
        """The fault in `status` on every actuator it hits, latched, at zero current."""
        code = ep["code"]

        def safe(st: dict[str, Any]) -> bool:
            acts = st["actuators"]
            applied = st["daq"].get("diagnostics", {}).get("applied", {})
            return all(
                acts[n]["fault"] == code
                and acts[n]["latch"] is not None
                and acts[n]["command_a"] == 0.0
                and applied.get(n) == 0.0
                for n in hit
            )

        try:
            st = self._wait(safe, 10.0)
            ep["status_t"] = st["t"]
        except TimeoutError as err:
            ep["problems"].append(f"not in status as {code} at zero current: {err}")

    def clear(self, name: str, reason: str) -> tuple[bool, str]:
        """`clear NAME`: whether the loop accepted it, and its message. Through the real CLI
        every `CLI_EVERY`-th time (its start-up costs seconds of CPU on a loaded machine),
        else as the CLI does it: the request, then the loop's decision in `status`, found by
        the request's id."""
        self.clears += 1
        if self.clears % CLI_EVERY == 1:
            r = self.d.cli("clear", name, "--reason", reason)
            return r.returncode == 0, (r.stdout + r.stderr).strip()
        rid = f"soak-{self.clears}"
        reply = self.d.request("clear", id=rid, actuator=name, reason=reason)
        if not reply.get("ok"):
            return False, str(reply.get("reason"))
        st = self._wait(lambda st: (st["actuators"][name]["last_clear"] or {}).get("id") == rid, 10)
        last = st["actuators"][name]["last_clear"]
        return bool(last["ok"]), str(last["message"])

    def _clear(self, name: str, ep: dict[str, Any]) -> bool:
        """Clear `name` until accepted (the cause needs a period or two to go)."""
        for attempt in range(10):
            ok, msg = self.clear(name, f"soak: {ep['kind']} over")
            if ok:
                ep.setdefault("clear_attempts", {})[name] = attempt + 1
                return True
            time.sleep(0.2)
        ep["problems"].append(f"clear of {name} never accepted: {msg}")
        return False

    # -- the run -------------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        self._write_good()
        self.d = SoakDaemon(self.files.config, self.files.sock, self.s.out / "daemon.stderr")
        wall0 = time.monotonic()
        self.d.wait_ready()
        sampler = Sampler(self.d.proc.pid, self.s.rss_every_s)
        sampler.start()
        end = wall0 + self.s.duration_s
        crashed = None
        try:
            for action in self.s.first:
                getattr(self, f"act_{action}")()
            while time.monotonic() < end and self.d.alive():
                self._one_action()
                time.sleep(self.rng.uniform(*self.s.gap_s))
        except Exception as err:  # the soak reports, it does not stop with a traceback
            crashed = f"{type(err).__name__}: {err}"
        final = None if not self.d.alive() else self._final_status()
        sampler.stop()
        died = not self.d.alive()
        code = self.d.stop()
        shutil.rmtree(self.sockdir, ignore_errors=True)
        for kind in KINDS:
            self.injector.end(kind)
        summary = self._summary(time.monotonic() - wall0, sampler.samples, final, code, died)
        if crashed:
            summary["driver_error"] = crashed
        (self.s.out / "summary.json").write_text(json.dumps(summary, indent=1))
        return summary

    def _one_action(self) -> None:
        names = sorted(self.s.actions)
        action = self.rng.choices(names, weights=[self.s.actions[n] for n in names])[0]
        getattr(self, f"act_{action}")()

    def _final_status(self) -> dict[str, Any] | None:
        try:
            return self.d.status()
        except ControlError:
            return None

    def _summary(
        self,
        wall_s: float,
        rss: list[tuple[float, int]],
        final: dict[str, Any] | None,
        code: int,
        died: bool,
    ) -> dict[str, Any]:
        logs = sorted(self.files.logs.glob("*.mcap"))
        log, self.periods = check_log(
            logs[-1], self.injector.journal(), self.counts.episodes, self.s.period_s
        )
        log.update(daemon_counts(self.s.out / "daemon.stderr"))
        eps = self.counts.episodes
        answered = [e for e in eps if e["answered"] and e.get("log_ok")]
        return {
            "settings": {**asdict(self.s), "out": str(self.s.out)},
            "wall_s": wall_s,
            "exit_code": code,
            "crashes": int(died or code != 0 or len(logs) != 1),
            "rss": rss_summary(rss),
            "rss_samples": rss,
            "loop": (final or {}).get("loop"),
            "faults": {
                "injected": len(eps),
                "answered": len(answered),
                "by_kind": _by_kind(eps),
                "unanswered": [e for e in eps if e not in answered],
                "episodes": eps,
            },
            "reloads": {
                "ok": self.counts.reloads_ok,
                "refused": self.counts.reloads_refused,
                "unexpected": self.counts.reload_mismatch,
            },
            "unplanned_latches": self.counts.unplanned,
            "requests": {"sent": self.counts.requests, "refused": self.counts.refused_requests},
            "driver_errors": self.counts.errors[:50],
            "log": log,
        }


def _running(a: Mapping[str, Any]) -> bool:
    return not a["idle"] and a["fault"] == "none" and a["latch"] is None


def _by_kind(eps: list[dict[str, Any]]) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for e in eps:
        n = out.setdefault(e["kind"], [0, 0])
        n[0] += 1
        n[1] += bool(e["answered"] and e.get("log_ok"))
    return out


def rss_summary(samples: list[tuple[float, int]]) -> dict[str, Any]:
    """RSS first, last, max (MB) and the least-squares slope over the last 3/4 (MB per hour)."""
    if not samples:
        return {}
    mb = [(t, kb / 1024) for t, kb in samples]
    tail = mb[len(mb) // 4 :]
    slope = math.nan
    if len(tail) >= 2:
        tm = sum(t for t, _ in tail) / len(tail)
        ym = sum(y for _, y in tail) / len(tail)
        var = sum((t - tm) ** 2 for t, _ in tail)
        if var > 0:
            slope = sum((t - tm) * (y - ym) for t, y in tail) / var * 3600.0
    return {
        "first_mb": mb[0][1],
        "last_mb": mb[-1][1],
        "max_mb": max(y for _, y in mb),
        "slope_mb_per_h_last_3_4": slope,
        "samples": len(mb),
    }


# -- the log read back ----------------------------------------------------------------------------


def _windows(journal: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The journal's on/off switches paired into fault windows (kind, actuator, t_on, t_off)."""
    open_: dict[str, dict[str, Any]] = {}
    out = []
    for rec in journal:
        if rec["on"]:
            open_[rec["kind"]] = {**rec, "t_on": rec["t"], "t_off": math.inf}
            if "period" in rec:
                open_[rec["kind"]]["period"] = rec["period"]
        elif rec["kind"] in open_:
            w = open_.pop(rec["kind"])
            w["t_off"] = rec["t"]
            out.append(w)
    return out + list(open_.values())


@dataclass
class Periods:
    """A log's periods in order: `/loop` per period, every event and each actuator's command
    with the index of the period it was logged in (the messages of a period come before its
    `/loop`), so that delays are counted in periods even where the loop's time stood still."""

    loops: list[dict[str, Any]] = field(default_factory=list)
    events: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    commands: dict[str, list[tuple[int, float]]] = field(default_factory=dict)

    @classmethod
    def read(cls, path: Path) -> Periods:
        controls = {f"/sma/{n}/control": n for n in ACTUATORS}
        out = cls(commands={n: [] for n in ACTUATORS})
        for m in read_log(path, topics=["/loop", "/events", *controls]).messages:
            k = len(out.loops)
            if m.topic == "/loop":
                out.loops.append(m.data)
            elif m.topic == "/events":
                out.events.append((k, m.data))
            else:
                out.commands[controls[m.topic]].append((k, m.data["command_a"]))
        return out

    def period_at(self, t: float) -> int:
        """The first period whose loop time is `t` or later."""
        return next((k for k, m in enumerate(self.loops) if m["t"] >= t - 1e-9), len(self.loops))

    def first_event(self, code: str, actuator: str, k0: int) -> int | None:
        """The period of the first event `code` on `actuator` from period `k0` on."""
        return next(
            (
                k
                for k, e in self.events
                if k >= k0 and e["code"] == code and e["actuator"] == actuator
            ),
            None,
        )


def check_log(
    path: Path, journal: list[dict[str, Any]], episodes: list[dict[str, Any]], period_s: float
) -> tuple[dict[str, Any], list[tuple[float, float]]]:
    """The log read back: every message valid, `/loop` without unexplained gaps, every
    episode's fault on `/events` within its detection time (in periods) and its actuators at
    zero current from then until their clear. Marks each episode's `log_ok`. Also the
    (t, period_us) of every period, for the plot."""
    validated = validate_log(path) if read_log(path, topics=[]).complete else None
    log = Periods.read(path)
    windows = _windows(journal)
    for ep, w in zip(episodes, windows, strict=False):
        _check_episode(ep, w, log, period_s)
    loops, events = log.loops, [e for _, e in log.events]
    commands = [c for cs in log.commands.values() for _, c in cs]
    summary = {
        "path": str(path),
        "complete": validated is not None,
        "messages_validated": validated,
        "periods": len(loops),
        "overruns": sum(bool(m["overrun"]) for m in loops),
        "overruns_outside_slow_faults": _overruns(loops, windows),
        "skipped": sum(int(m["skipped"]) for m in loops),
        "log_dropped": max((int(m["log_dropped"]) for m in loops), default=0),
        "gaps": _gaps(loops, windows, period_s),
        "max_command_a": max(commands, default=0.0),
        "min_command_a": min(commands, default=0.0),
        "loop_errors": sum(e["code"] == "loop_error" for e in events),
        "unhealthy_events": sum(e["code"] == "unhealthy" for e in events),
        "unplanned_fault_events": _unplanned(events, episodes, period_s),
    }
    return summary, [(m["t"], m["period_us"]) for m in loops if m["period_us"] is not None]


def _check_episode(ep: dict[str, Any], w: dict[str, Any], log: Periods, period_s: float) -> None:
    """One episode against its journal window and the log (see `check_log`)."""
    problems = []
    if w["kind"] != ep["kind"]:
        problems.append(f"journal window {w['kind']} for episode {ep['kind']}")
    ep["t_on"], ep["t_off"] = w["t_on"], w["t_off"]
    # The period the backend saw the fault in (by its reads; its time, in a failed read's
    # period, is only the loop's guess).
    k_on = w.get("period", log.period_at(w["t_on"] - 0.5 * period_s))
    allowed = math.ceil(detect_s(ep["kind"]) / period_s + 1e-9) + 2
    ep["detect_periods"] = {}
    for name in ep["actuators"]:
        k_hit = log.first_event(ep["code"], name, k_on)
        if k_hit is None:
            problems.append(f"no {ep['code']} event for {name} after t = {w['t_on']:.3f}")
            continue
        ep["detect_periods"][name] = k_hit - k_on
        if k_hit - k_on > allowed:
            problems.append(
                f"{name}: {ep['code']} after {k_hit - k_on} periods (allowed {allowed})"
            )
        k_clear = log.first_event("fault_latch_cleared", name, k_hit)
        end = len(log.loops) if k_clear is None else k_clear
        driven = [c for k, c in log.commands[name] if k_hit < k < end and c != 0.0]
        if driven:
            problems.append(f"{name}: {len(driven)} periods driven while latched ({driven[:3]})")
    ep["log_problems"] = problems
    ep["log_ok"] = not problems


def daemon_counts(stderr: Path) -> dict[str, int | None]:
    """The periods and log messages the daemon counted itself, from its last line."""
    m = re.search(r"stopped: (\d+) periods.*\((\d+) messages, (\d+) dropped\)", stderr.read_text())
    if m is None:
        return {"daemon_periods": None, "daemon_messages": None}
    return {"daemon_periods": int(m[1]), "daemon_messages": int(m[2])}


def _overruns(loops: list[dict[str, Any]], windows: list[dict[str, Any]]) -> int:
    """Overruns outside the slow-read faults (those overrun by design): the machine's load."""
    slow = [(w["t_on"], w["t_off"] + 1.0) for w in windows if w["kind"] == "slow"]
    return sum(bool(m["overrun"]) and not any(a <= m["t"] <= b for a, b in slow) for m in loops)


def _unplanned(
    events: list[dict[str, Any]], episodes: list[dict[str, Any]], period_s: float
) -> list[dict[str, Any]]:
    """Fault events on an actuator outside every injected fault's window (from a little before
    its start to its clear), e.g. a loop stalled by the machine's load past a staleness limit."""
    out = []
    for e in events:
        if e["code"] not in FAULT_CODES or not e["actuator"]:
            continue
        if not any(
            e["actuator"] in ep["actuators"]
            and ep.get("t_on", math.inf) - 2 * period_s <= e["t"] <= ep.get("t_off", -1.0) + 5.0
            for ep in episodes
        ):
            out.append({k: e[k] for k in ("t", "code", "actuator", "message")})
    return out


def _gaps(loops: list[dict[str, Any]], windows: list[dict[str, Any]], period_s: float) -> dict:
    """Periods missing from `/loop`: consecutive messages further apart in loop time than the
    daemon's own `period_us` of the later one says, by most of a period (the loop's time is
    the sample's, read a little after the period began: that jitter is not a gap). Inside a
    read-failure window the loop's time is guessed (a period a period), so those are counted
    apart. Also the periods that began late by more than a period (the machine's load)."""
    guessed = [(w["t_on"], w["t_off"] + 1.0) for w in windows if w["kind"] in DAQ_DOWN]
    unexplained, by_fault, longest = 0, 0, 0.0
    for prev, m in itertools.pairwise(loops):
        dt = m["t"] - prev["t"]
        if m["period_us"] is None or dt - m["period_us"] / 1e6 <= 0.9 * period_s:
            continue
        if any(a <= m["t"] <= b for a, b in guessed):
            by_fault += 1
        else:
            unexplained += 1
            longest = max(longest, dt)
    late = sum(m["period_us"] is not None and m["period_us"] > 2e6 * period_s for m in loops)
    return {
        "unexplained": unexplained,
        "in_read_faults": by_fault,
        "longest_unexplained_s": longest,
        "periods_over_2x": late,
    }


def plot(summary: Mapping[str, Any], periods: list[tuple[float, float]], path: Path) -> Path:
    """RSS and the period over time, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=False)
    rss = summary["rss_samples"]
    ax1.plot([t / 60 for t, _ in rss], [kb / 1024 for _, kb in rss], lw=1)
    ax1.set_ylabel("daemon RSS (MB)")
    ax1.set_xlabel("wall time (min)")
    ax1.set_title(f"soak, seed {summary['settings']['seed']}: RSS")
    ax2.plot([t / 60 for t, _ in periods], [p / 1e3 for _, p in periods], ",", alpha=0.4)
    span = periods[-1][0] if periods else 0.0
    bin_s = 60.0 if span > 600 else 10.0  # the longest period per bin, as a line
    bins: dict[int, list[float]] = {}
    for t, p in periods:
        bins.setdefault(int(t // bin_s), []).append(p / 1e3)
    ax2.plot(
        [(b + 0.5) * bin_s / 60 for b in bins],
        [max(v) for v in bins.values()],
        "r-",
        lw=1,
        label=f"longest per {bin_s:g} s",
    )
    ax2.legend(loc="upper right")
    ax2.set_ylabel("period (ms)")
    ax2.set_xlabel("loop time (min)")
    ax2.set_yscale("log")
    ax2.set_title("period (time since the previous period began)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def verdict(summary: Mapping[str, Any]) -> list[str]:
    """What went wrong in a soak (empty: nothing): an unanswered fault, a reload that did not do
    what it should, a crash, a driver error, an invalid or gappy log, an output out of limits."""
    out = []
    f, log = summary["faults"], summary["log"]
    if f["answered"] != f["injected"]:
        out.append(f"{f['injected'] - f['answered']} of {f['injected']} faults unanswered")
    for e in f["unanswered"]:
        out.append(f"  {e['kind']}: {e['problems'] + e.get('log_problems', [])}")
    if summary["reloads"]["unexpected"]:
        out.append(f"reloads not as expected: {summary['reloads']['unexpected']}")
    if summary["crashes"]:
        out.append(f"the daemon crashed or did not exit cleanly (code {summary['exit_code']})")
    if "driver_error" in summary:
        out.append(f"the soak's driver stopped: {summary['driver_error']}")
    if not log["complete"] or not log["messages_validated"]:
        out.append("the log is not complete and valid")
    counted = (log.get("daemon_periods"), log.get("daemon_messages"))
    if counted != (log["periods"], log["messages_validated"]):
        out.append(
            f"the daemon counted {counted} periods and messages, the log holds "
            f"{(log['periods'], log['messages_validated'])}"
        )
    if log["gaps"]["unexplained"] or log["log_dropped"] or log["loop_errors"]:
        out.append(f"log gaps {log['gaps']}, {log['log_dropped']} dropped, loop errors")
    if log["min_command_a"] < 0.0 or log["max_command_a"] > U_MAX_LIMIT:
        out.append(f"a command outside [0, {U_MAX_LIMIT}] A")
    return out


def run_soak(settings: SoakSettings, png: Path | None = None) -> dict[str, Any]:
    """Run one soak (see the module doc); the summary (and the plot at `png`)."""
    soak = Soak(settings)
    summary = soak.run()
    if png is not None:
        plot(summary, soak.periods, png)
    return summary


if __name__ == "__main__":  # pragma: no cover (benches/soak.py is the script)
    sys.exit("run benches/soak.py")
