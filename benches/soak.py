"""The soak (issue 17, must 9): the daemon in real time on the simulated wire for an hour, with
random setpoints, trajectories and modes, SIGHUP reloads (good and bad) and injected faults.

    python benches/soak.py [--duration 3600] [--seed 0] [--out soak-out] [--period 0.03]

Writes `summary.json` (RSS first/last/max and its slope over the last 3/4, periods, overruns,
faults injected and answered, reloads ok and refused, crashes, the log read back) and
`soak.png` (RSS and period over time) to `--out`, prints the headline figures, and exits 1 when
a fault went unanswered, a reload did not do what it should, the daemon crashed or the log is
not valid. The machinery is `tests/soak.py`; `tests/test_soak.py` runs 20 s of it in CI. A
measurement as much as a check: overruns depend on the machine's load and are reported.
"""

import argparse
import json
import sys
from pathlib import Path

import tests_path  # noqa: F401  (tests/ on the path: the soak and its DAQ)

# isort: split
from soak import SoakSettings, run_soak, verdict


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=3600.0, help="wall seconds (3600)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--period", type=float, default=0.03, help="the daemon's period_s")
    p.add_argument("--out", type=Path, default=Path("soak-out"))
    args = p.parse_args()
    settings = SoakSettings(
        out=args.out.resolve(), duration_s=args.duration, seed=args.seed, period_s=args.period
    )
    summary = run_soak(settings, png=settings.out / "soak.png")
    head = {k: v for k, v in summary.items() if k not in ("rss_samples", "settings")}
    head["faults"] = {k: v for k, v in summary["faults"].items() if k != "unanswered"}
    print(json.dumps(head, indent=1))
    problems = verdict(summary)
    for line in problems:
        print(f"FAIL: {line}", file=sys.stderr)
    print(f"summary: {settings.out / 'summary.json'}; plot: {settings.out / 'soak.png'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
