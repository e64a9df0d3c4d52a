"""Regenerate the built-in model, `python/smactl/data/default_model.json`.

The daemon and the demo use it when no model file is configured. It is the thesis protocol
(13 FOD + 13 FOA curves, 150-500 mA at 5 mA/s) run on the default simulated wire
(`flexinol_90c`, noise seed 0), exactly what this command does:

    smactl identify --backend sim --plant flexinol_90c --seed 0 \
        --out python/smactl/data/default_model.json --log DIR/default_model.mcap

Usage:

    python benches/make_default_model.py            # rewrite the shipped file
    python benches/make_default_model.py --check    # regenerate in a temporary directory and
                                                    # compare with the shipped file (exit 1 if not
                                                    # identical)
    python benches/make_default_model.py --log DIR  # keep the identification log in DIR

Deterministic: the same smactl version on the same platform gives the same bytes (the model's
provenance records the version, the settings and the log's file name).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from smactl.cli import main as smactl

SHIPPED = Path(__file__).resolve().parents[1] / "python" / "smactl" / "data" / "default_model.json"
ARGS = ["identify", "--backend", "sim", "--plant", "flexinol_90c", "--seed", "0", "--force"]


def generate(out: Path, log_dir: Path, quiet: bool = False) -> None:
    """Runs the identification into `out`, the log into `log_dir/default_model.mcap`."""
    log = log_dir / "default_model.mcap"
    code = smactl([*ARGS, "--out", str(out), "--log", str(log), *(["--quiet"] if quiet else [])])
    if code:
        raise SystemExit(code)


def run() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not overwrite")
    parser.add_argument("--log", type=Path, help="directory to keep the log in")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log_dir = args.log or Path(tmp)
        if args.check:
            out = Path(tmp) / "default_model.json"
            generate(out, log_dir, quiet=True)
            same = out.read_bytes() == SHIPPED.read_bytes()
            print(f"{SHIPPED}: {'identical' if same else 'DIFFERS from a fresh identification'}")
            return 0 if same else 1
        generate(SHIPPED, log_dir)
    return 0


if __name__ == "__main__":
    sys.exit(run())
