"""The soak in short (issue 17, must 9): 20 s of `benches/soak.py`'s run, seeded, with more
faults than the hour's mix, asserting what the hour asserts: every injected fault answered (in
`status` and on `/events` within its detection time, counted in periods from the log; at zero
current; `clear` refused while it lasts and accepted after), every reload as expected (good
ones applied, bad ones refused with the old config kept), no crash, the log complete and every
message valid, no period missing from `/loop`, no command outside [0, u_max_a]. The daemon's RSS
is sampled but not judged here: 20 s say nothing about a leak (the hour's figures are in the
issue's note)."""

from __future__ import annotations

from pathlib import Path

from soak import SoakSettings, run_soak, verdict

#: More faults than the hour's mix; and first, whatever the machine's load leaves time for, two
#: faults and a reload of each kind.
ACTIONS = {"set": 2, "traj": 1, "mode": 1, "reload": 1, "bad_reload": 1, "fault": 5}
FIRST = ("fault", "reload", "bad_reload", "fault")


def test_a_short_soak_answers_every_fault(tmp_path: Path) -> None:
    settings = SoakSettings(
        out=tmp_path / "soak",
        duration_s=20.0,
        seed=17,
        rss_every_s=1.0,
        gap_s=(0.2, 0.5),
        actions=ACTIONS,
        first=FIRST,
    )
    summary = run_soak(settings, png=tmp_path / "soak.png")
    assert verdict(summary) == []
    faults, log = summary["faults"], summary["log"]
    assert faults["injected"] >= 2 and faults["answered"] == faults["injected"]
    assert summary["reloads"]["ok"] >= 1 and summary["reloads"]["refused"] >= 1
    assert summary["crashes"] == 0 and summary["exit_code"] == 0
    assert log["complete"] and log["messages_validated"] > 1000
    assert log["periods"] > 100 and log["gaps"]["unexplained"] == 0
    assert summary["rss"]["samples"] >= 5
    assert (tmp_path / "soak.png").stat().st_size > 10_000
