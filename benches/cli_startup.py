"""How long `smactl` takes to start, per command, side by side with the bare interpreter in the
same run: each command run `--repeat` times as a fresh process (against a socket with no daemon,
so the time is the start-up and the client's work, not a daemon's reply), the median and the
spread; then, for one run of each under `python -X importtime`, the imports that cost most and
whether NumPy or pydantic were among them.

    python benches/cli_startup.py [--repeat 15] [--top 5]

The issue's budget (issue 21, must 2): `--version`, `set`, `traj`, `status` and `stop` in 0.3 s
or less on a quiet machine, the client path importing neither NumPy nor pydantic. The figures
are in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: (label, arguments after `python`); `{sock}` and `{csv}` are filled in.
CASES: list[tuple[str, list[str]]] = [
    ("python -c pass", ["-c", "pass"]),
    ("smactl --version", ["-m", "smactl.cli", "--version"]),
    ("smactl set 0.02", ["-m", "smactl.cli", "set", "0.02", "--socket", "{sock}"]),
    (
        "smactl traj step",
        [
            *("-m", "smactl.cli", "traj", "step"),
            *("--levels", "0.01,0.02", "--dwell", "1", "--socket", "{sock}"),
        ],
    ),
    ("smactl traj file", ["-m", "smactl.cli", "traj", "file", "{csv}", "--socket", "{sock}"]),
    ("smactl status", ["-m", "smactl.cli", "status", "--socket", "{sock}"]),
    ("smactl stop", ["-m", "smactl.cli", "stop", "--socket", "{sock}"]),
    ("smactl identify --help", ["-m", "smactl.cli", "identify", "--help"]),
]
HEAVY = ("numpy", "pydantic", "scipy", "matplotlib", "tqdm")
_IMPORT = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)")


def _argv(args: list[str], sock: Path, csv: Path) -> list[str]:
    return [sys.executable, *(a.format(sock=sock, csv=csv) for a in args)]


def _time(argv: list[str], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=False)
        out.append(time.perf_counter() - t0)
    return out


def _imports(argv: list[str]) -> list[tuple[int, str, int]]:
    """(cumulative us, module, nesting depth) of every import of one `-X importtime` run."""
    r = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], capture_output=True, text=True)
    found = []
    for line in r.stderr.splitlines():
        m = _IMPORT.match(line)
        if m:
            found.append((int(m.group(2)), m.group(4), len(m.group(3))))
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--top", type=int, default=5, help="imports listed per command")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sock, csv = Path(tmp) / "none.sock", Path(tmp) / "ref.csv"
        csv.write_text("t,value\n0,0.01\n1,0.02\n")
        print(f"{'command':<24} {'median s':>9} {'min s':>7} {'max s':>7}  heavy imports")
        for label, args in CASES:
            argv = _argv(args, sock, csv)
            times = _time(argv, a.repeat)
            imported = _imports(argv)
            heavy = sorted({n.split(".")[0] for _, n, _ in imported} & set(HEAVY))
            print(
                f"{label:<24} {statistics.median(times):9.3f} {min(times):7.3f} "
                f"{max(times):7.3f}  {', '.join(heavy) or 'none'}"
            )
            top = sorted((us, n) for us, n, depth in imported if depth <= 1)[::-1][: a.top]
            print("    " + ", ".join(f"{name} {us / 1e3:.0f} ms" for us, name in top))


if __name__ == "__main__":
    main()
