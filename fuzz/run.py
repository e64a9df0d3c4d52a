"""Run smactl's fuzzers by hand (fuzz/README.md):

    PYTHONPATH=python python fuzz/run.py --target config --n 100000
    PYTHONPATH=python python fuzz/run.py --target all --n 100000 --seed 1

Prints progress every `--every` inputs and, per target, a summary: inputs, time, inputs per
second, the outcomes, every distinct crash with its first input and where it was raised. Exit
code 1 if any target crashed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from smactl_fuzz import NAMES, harness, target


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module doc)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--target", choices=[*NAMES, "all"], default="all")
    p.add_argument("--n", type=int, default=100_000, help="inputs per target")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=int, default=10_000, help="progress every N inputs")
    args = p.parse_args(argv)
    names = list(NAMES) if args.target == "all" else [args.target]
    crashed = False
    for name in names:
        report = harness.run(
            target(name),
            args.n,
            seed=args.seed,
            progress=lambda r: print(
                f"  {r.target}: {r.inputs} inputs, {r.seconds:.0f} s, "
                f"{sum(c.count for c in r.crashes.values())} crashes",
                flush=True,
            ),
            every=args.every,
        )
        print(report.summary(), flush=True)
        crashed |= bool(report.crashes)
    return 1 if crashed else 0


if __name__ == "__main__":
    sys.exit(main())
