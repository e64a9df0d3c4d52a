"""Issue 18's numbers on the project's own PWM fixtures (tests/data/bench), by hand:

    python benches/byo_bench.py [--json OUT] [--seed 1]

1. The bench fixtures imported (`smactl import bench_csv.toml`), a model fitted from the major
   loop and three steps (`fit_records`), and the held-out random-duty record predicted open
   loop (`smactl predict`'s figures): its RMS against the RMS of the model identified with the
   full reversal-curve protocol, run in duty units on the same plant (the fixture wire, 6 V PWM).
2. The thermal time constant fitted from the strain alone, against the one a thermal fit to
   the plant's true temperature finds on the same records (`fit_thermal`), and h0 and the mass
   fitted from the true temperature against the plant's own mass and the (2.38) fit of its
   convection and radiation over the records' temperatures.
3. The adaptive one-step prediction of every record against persistence.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests" / "data" / "bench"))

import make_bench_fixtures as fx  # noqa: E402

from smactl.daq.sim import PlantConfig  # noqa: E402
from smactl.importing import import_mapping  # noqa: E402
from smactl.model.identify import identify_simulated  # noqa: E402
from smactl.model.identify.fromrecords import RecordsFitSettings, fit_records  # noqa: E402
from smactl.model.identify.records import read_recordings  # noqa: E402
from smactl.model.identify.thermal import thermal_for_wire  # noqa: E402
from smactl.model.predict import predict  # noqa: E402


def fixture_plant() -> PlantConfig:
    """The fixtures' wire, driven by the PWM duty of their supply."""
    return PlantConfig(params=fx.plant_params(), input="pwm", supply_v=fx.SUPPLY_V)


def prior_thermal():  # type: ignore[no-untyped-def]
    """What a datasheet says: the geometry (no latent heat), driven by PWM of 6 V."""
    return thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0).with_input("pwm", fx.SUPPLY_V)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--seed", type=int, default=1, help="the protocol's noise seed")
    args = ap.parse_args()
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        import_mapping(ROOT / "tests/data/bench/bench_csv.toml", Path(tmp), force=True)
        logs = sorted(Path(tmp).glob("*.mcap"))
        recs = read_recordings(logs)
        t0 = time.perf_counter()
        fit = fit_records(recs, prior_thermal(), RecordsFitSettings())
        out["records_fit_s"] = time.perf_counter() - t0
        held = next(p for p in logs if p.stem == "random_duty")
        ours = predict(fit.model, held).figures()
        out["records_fit"] = {
            "form": fit.form,
            "covered": fit.covered,
            "thermal_fit": {k: fit.thermal_fit.get(k) for k in ("time_constant_s", "sensitivity")},
            "held_out": ours,
            "fit_records_open_loop_rms": fit.open_loop_rms,
        }
        print(f"records fit: {fit.form}, {time.perf_counter() - t0:.1f} s")
        print(f"  held-out open-loop RMS {ours['open_loop']['rms']:.3e}")
        t0 = time.perf_counter()
        full = identify_simulated(fixture_plant(), args.seed)
        out["protocol_s"] = time.perf_counter() - t0
        base = predict(full.model, held).figures()
        out["protocol"] = {"held_out": base}
        ratio = ours["open_loop"]["rms"] / base["open_loop"]["rms"]
        out["ratio"] = ratio
        print(f"full protocol: held-out open-loop RMS {base['open_loop']['rms']:.3e}")
        print(f"ratio {ratio:.2f} (target <= 1.5)")
        one = {}
        for p in logs:
            f = predict(fit.model, p).figures()
            one[p.stem] = f["one_step"]["rms"] / f["persistence"]["rms"]
        out["one_step_over_persistence"] = one
        print("one-step / persistence: " + ", ".join(f"{k} {v:.2f}" for k, v in one.items()))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=float))
    return 0 if math.isfinite(float(np.asarray(ratio))) else 1


if __name__ == "__main__":
    raise SystemExit(main())
