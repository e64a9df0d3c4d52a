"""`smactl pid` end to end: the daemon as a real subprocess on the simulated wire, its PID gains
changed live through the real CLI and a real socket client, its MCAP log read back and
replayed afterwards (docs/protocol.md, `pid`)."""

from __future__ import annotations

import dataclasses
import json

import pyarrow.parquet as pq

from daemon_helpers import DaemonProc, sim_actuator, thin_config
from daemon_logs import events, only_log, validate_all
from smactl.cli.commands.common import ExitCode
from smactl.control import ControlClient
from smactl.export import export_parquet
from smactl.mcaplog import read_log
from smactl.replay import open_log, replay

GAINS = ("kp", "ti", "td", "n_filter", "tt")


def test_pid_gains_change_live_are_logged_refused_and_replayed(tmp_path, sockdir, model_file):
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    cfg = thin_config(tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=0.03)
    d = DaemonProc(cfg, sock)
    try:
        st = d.wait_ready()
        first = st["actuators"]["wire1"]["pid"]
        assert first["changed_t"] is None and first["kp"] < 0
        shown = d.cli("pid")
        assert shown.returncode == 0, shown.stderr
        assert f"kp {first['kp']:g} A/strain" in shown.stdout and "the config's" in shown.stdout
        d.wait_until(2.0)

        # Refused, by the CLI and by a raw client: exit code 4, the value named, nothing changed.
        for args, why in [
            (("pid", "--ti", "-1"), "pid.ti must be finite and > 0, got -1"),
            (("pid", "--td", "-0.5", "--kp", "-10"), "pid.td must be finite and >= 0, got -0.5"),
            (("pid", "--n-filter", "0"), "pid.n_filter must be finite and > 0, got 0"),
            (("pid", "--kp", "-10", "-a", "nope"), "unknown actuator 'nope'"),
        ]:
            r = d.cli(*args)
            assert r.returncode == ExitCode.REFUSED and why in r.stderr, (args, r.stderr)
            assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        r = d.cli("pid", "--kp", "nan")
        assert r.returncode == ExitCode.USAGE and "not a finite number" in r.stderr, r.stderr
        with ControlClient(sock) as c:
            for req, why in [
                ({"cmd": "pid"}, "give at least one gain"),
                ({"cmd": "pid", "kp": "-10"}, "kp"),
                ({"cmd": "pid", "kp": -10, "ts": 0.01}, "ts: unknown key"),
                ({"cmd": "pid", "kp": True}, "kp"),
            ]:
                reply = c.call(req)
                assert not reply["ok"] and why in reply["reason"], (req, reply)
        t_refused = d.status()["t"]
        assert d.wait_until(t_refused + 0.3)["actuators"]["wire1"]["pid"] == first

        # Accepted: in force from the next period, shown by status (and by `smactl pid`).
        r = d.cli("pid", "--kp", "-60", "--ti", "2.5")
        assert r.returncode == 0 and "queued" in r.stdout, r.stderr
        t_set = d.status()["t"]
        now = d.wait_until(t_set + 0.3)["actuators"]["wire1"]
        pid = now["pid"]
        assert (pid["kp"], pid["ti"]) == (-60.0, 2.5)
        assert {k: pid[k] for k in ("td", "n_filter", "tt")} == {
            k: first[k] for k in ("td", "n_filter", "tt")
        }
        assert pid["changed_t"] is not None and pid["changed_t"] >= t_refused
        assert now["fault"] == "none" and now["mode"] == "pid"
        shown = d.cli("pid", "-a", "wire1")
        assert "kp -60 A/strain, ti 2.5 s" in shown.stdout and "set at t =" in shown.stdout
        assert "pid: kp -60" in d.cli("status").stdout
        d.wait_until(t_set + 2.0)
        assert d.stop() == 0
    finally:
        d.kill()

    path = only_log(logs)
    log = read_log(path)
    validate_all(log)
    pid_requests = [c for c in log.topic("/commands") if c.get("cmd") == "pid"]
    refused = [c for c in pid_requests if not c["accepted"]]
    accepted = [c for c in pid_requests if c["accepted"]]
    assert len(refused) == 8 and len(accepted) == 1, pid_requests
    assert any("pid.ti must be finite and > 0, got -1" in c["reason"] for c in refused)
    assert '"kp": -60.0' in accepted[0]["request"] and accepted[0]["reason"] is None
    (change,) = events(log, "pid_gains_changed", "wire1")
    assert change["gains"] == {**{k: first[k] for k in GAINS}, "kp": -60.0, "ti": 2.5}
    assert "kp " in change["message"] and "-> -60" in change["message"]
    period = change["period"]
    state = log.topic("/sma/wire1/state")
    assert 0 < period < len(state) and state[period]["t"] > change["t"] - 1e-9

    # The replay applies the change where the loop did: bit for bit. Without it the
    # controller's decisions part from the recorded ones from that very period on.
    run = open_log(path)
    again = replay(run)
    assert again.bit_exact, again.message()
    kept = [e for e in run.events if e.get("code") != "pid_gains_changed"]
    blind = replay(dataclasses.replace(run, events=kept))
    assert blind.mismatch is not None and blind.mismatch.step >= period, blind.message()

    # The daemon's log as tables (`smactl export`): the requests and the event, as logged.
    tables = export_parquet([path], tmp_path / "tables").tables
    rows = pq.read_table(tables["commands"][0]).to_pylist()
    assert [r["reason"] for r in rows if r["cmd"] == "pid"] == [c["reason"] for c in pid_requests]
    (ev,) = [
        e for e in pq.read_table(tables["events"][0]).to_pylist() if e["code"] == change["code"]
    ]
    assert json.loads(ev["gains"]) == change["gains"] and ev["period"] == period
    assert pq.read_table(tables["loop"][0]).num_rows == len(log.topic("/loop"))
