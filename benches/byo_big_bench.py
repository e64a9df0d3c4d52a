"""A stand-in for issue 18's real bench, by hand: a 0.5 mm x 1 m wire of the project's plant on
the PWM duty (0-7 %) of a 25 V supply, logged as that bench logs it (duty at 1 kHz, slider
position in metres at 100 Hz with 5 um noise, no current, no temperature): a slow major loop,
three steps from rest, and a held-out staircase. Imported, fitted and predicted by the CLI
alone, as a user with docs/bench.md would.

    python benches/byo_big_bench.py [--out DIR] [--const-r]

`--const-r` gives the plant a resistance that does not change with phase or temperature (the
model's assumption), to show how much of the open-loop error that is. Prints the open-loop and
one-step figures of every record in mm (the acceptance's 0.4 mm open loop on a held-out step
record and 0.15 mm one-step are for the real bench, not this one).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from smactl._core import Plant
from smactl.cli import main as smactl

DIAMETER_M, LENGTH_M, SUPPLY_V = 0.5e-3, 1.0, 25.0
DT = 1e-3
RECORDS = ("major", "step1", "step2", "step3", "held")


def plant_params(const_r: bool) -> dict[str, float]:
    """The default Flexinol scaled to 0.5 mm x 1 m (same stresses), noise off (the position
    logger adds its own)."""
    base = Plant.preset_params("flexinol_90c")
    area = (DIAMETER_M / base["diameter_m"]) ** 2
    p = {
        "diameter_m": DIAMETER_M,
        "length_m": LENGTH_M,
        "h_ref_w_per_m2_k": 37.74,
        "spring_force_n": base["spring_force_n"] * area,
        "spring_k_n_per_m": base["spring_k_n_per_m"] * area * base["length_m"] / LENGTH_M,
        "max_current_a": 10.0,
        **dict.fromkeys(
            "strain_noise_rms strain_quantum current_noise_rms_a current_quantum_a "
            "voltage_noise_rms_v voltage_quantum_v".split(),
            0.0,
        ),
    }
    if const_r:
        p.update(rho_martensite_ohm_m=1e-6, rho_austenite_ohm_m=1e-6, rho_temp_coeff_per_k=0.0)
    return p


def duty(name: str) -> np.ndarray:
    """A record's duty, one value per millisecond (0.1 % steps)."""
    if name == "major":  # 120 s up to 7 %, 20 s there, 120 s down
        t = np.arange(round(300 / DT)) * DT
        d = 0.07 * (np.clip((t - 10) / 120, 0, 1) - np.clip((t - 150) / 120, 0, 1))
    elif name.startswith("step"):  # 60 s at the level from rest, then 90 s off
        t = np.arange(round(160 / DT)) * DT
        level = {"step1": 0.035, "step2": 0.045, "step3": 0.07}[name]
        d = np.where((t >= 10) & (t < 70), level, 0.0)
    else:  # a staircase, 40 s per level
        levels = [0.03, 0.05, 0.04, 0.06, 0.02, 0.055, 0.0, 0.045]
        d = np.concatenate(
            [np.zeros(round(10 / DT))] + [np.full(round(40 / DT), v) for v in levels]
        )
    return np.round(d * 1000) / 1000


def write(folder: Path, const_r: bool) -> Path:
    """The CSV files of every record and the mapping that imports them."""
    rng = np.random.default_rng(5)
    for name in RECORDS:
        d = duty(name)
        plant = Plant(params=plant_params(const_r), seed=1)
        y = np.array([plant.step(float(u), DT, "pwm", SUPPLY_V)["strain_true"] for u in d])
        t = np.arange(d.size) * DT
        idx = np.arange(9, d.size, 10)
        x = 0.25 - LENGTH_M * y[idx] + rng.normal(0, 5e-6, idx.size)
        rows = "\n".join(f"{a:.3f},{b:.4f}" for a, b in zip(t, d, strict=True))
        (folder / f"{name}_duty.csv").write_text(f"t_s,duty\n{rows}\n")
        rows = "\n".join(f"{a:.3f},{b:.7f}" for a, b in zip((idx + 1) * DT, x, strict=True))
        (folder / f"{name}_pos.csv").write_text(f"t_s,pos_m\n{rows}\n")
    m = (
        'period_s = 0.03\nactuator = "wire"\n[time]\ncolumn = "t_s"\n[input]\ncolumn = "duty"\n'
        f'kind = "pwm"\nunit = "fraction"\nsupply_v = {SUPPLY_V}\n[output]\ncolumn = "pos_m"\n'
        'quantity = "position"\nunit = "m"\nsign = -1\n'
        f'gauge_length_m = {LENGTH_M}\nzero = "first"\nzero_strain = 0.0447\n'
    )
    for name in RECORDS:
        m += f'[[record]]\nname = "{name}"\nfile = "{name}_duty.csv"\n'
        m += "held_out = true\n" if name == "held" else ""
        m += f'[record.output]\nfile = "{name}_pos.csv"\n'
    (folder / "map.toml").write_text(m)
    return folder / "map.toml"


def run(folder: Path, const_r: bool) -> dict[str, dict[str, float]]:
    """Import, fit, predict: every record's figures in mm."""
    mapping = write(folder, const_r)
    imp, preds = folder / "imported", folder / "predicted"
    preds.mkdir(exist_ok=True)
    assert smactl(["import", str(mapping), "--out", str(imp), "--force"]) == 0
    model = folder / "wire.json"
    wire = ["--wire", str(DIAMETER_M), str(LENGTH_M)]
    logs = [str(imp / f"{n}.mcap") for n in RECORDS]
    assert smactl(["fit", *logs, *wire, "--out", str(model), "--force", "--quiet"]) == 0
    out = {}
    for name in RECORDS:
        js = preds / f"{name}.json"
        args = [str(model), str(imp / f"{name}.mcap"), "--out", str(preds / f"{name}.mcap")]
        assert smactl(["predict", *args, "--force", "--no-plot", "--json", str(js)]) == 0
        f = json.loads(js.read_text())
        out[name] = {k: 1e3 * LENGTH_M * f[k]["rms"] for k in ("open_loop", "one_step")}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="keep the files here (default: a temporary folder)")
    ap.add_argument("--const-r", action="store_true", help="a plant of constant resistance")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        figures = run(folder, args.const_r)
    for name, f in figures.items():
        print(
            f"{name:6} open loop {f['open_loop']:.3f} mm RMS, one step {f['one_step']:.4f} mm RMS"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
