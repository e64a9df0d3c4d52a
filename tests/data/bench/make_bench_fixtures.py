"""The bench fixtures of `smactl import` (issue 18, must 7): recordings of a PWM-driven bench
made by the project's own simulated plant, written as a user's logger would, in CSV and MAT.

The wire is not the default one: 0.1 mm x 15 cm (about 23 ohm cold), its spring scaled to the
same stresses, convection by Morgan's law, driven by the PWM duty of a 6 V supply. Two loggers,
as on a real bench:

- the driver's, at 1 kHz: `t_s` (s) and `duty` (0-1, 10-bit PWM steps);
- the position sensor's, at 100 Hz on its own clock (it started `POSITION_CLOCK_LAG_S` later, in
  milliseconds): `t_ms` and `position_mm`, the slider at the wire's end (it moves up as the wire
  contracts: `x = x0 - L strain + drift`), with its own zero per record, a slow drift, noise and
  1 um steps, and a dropout (nan) in `step_2`.

Records: `major_loop` (a slow ramp up to full contraction and back), `step_1` .. `step_3` (three
step heights) and `random_duty` (random levels, held out). Output: `csv/NAME_duty.csv` and
`csv/NAME_position.csv` per record, `mat/bench.mat` (one struct per record, the same data), and
`bench_csv.toml`, `bench_mat.toml`, the mappings that import them.

    python tests/data/bench/make_bench_fixtures.py            # rewrite the files here
    python tests/data/bench/make_bench_fixtures.py --out DIR  # somewhere else

Reproducible: same seed, same bytes. TEMPORARY: the plant takes a current only, so the duty is
converted at the edge, each 1 ms step, with the plant's present resistance R (its true one):
P = D Vs^2 / R, I = sqrt(P / R). When the input-kinds branch gives the plant a PWM driver, this
conversion goes and the driver takes the duty.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smactl._core import Plant

HERE = Path(__file__).resolve().parent
SEED = 18
#: The driver's supply, V, and its logger's rate.
SUPPLY_V = 6.0
DUTY_DT_S = 1e-3
#: The driver's duty resolution (0.1 %).
DUTY_STEPS = 1000
#: The position logger: its interval, how much later its clock started, its noise and steps.
POSITION_DT_S = 0.01
POSITION_CLOCK_LAG_S = 0.137
POSITION_NOISE_M = 2e-6
POSITION_QUANTUM_M = 1e-6
#: The wire: 0.1 mm x 15 cm.
DIAMETER_M = 0.1e-3
LENGTH_M = 0.15
#: The records: name -> (duration s, held out).
RECORDS: dict[str, tuple[float, bool]] = {
    "major_loop": (16.0, False),
    "step_1": (8.0, False),
    "step_2": (8.0, False),
    "step_3": (8.0, False),
    "random_duty": (16.0, True),
}
#: Largest duty (full contraction with margin, see the plant's steady states in the docstring's
#: wire: heating transforms from about 0.17 to 0.25).
DUTY_MAX = 0.3


#: The plant's own measurement noise and steps, all off.
_NOISE = (
    "strain_noise_rms strain_quantum current_noise_rms_a current_quantum_a voltage_noise_rms_v "
    "voltage_quantum_v"
).split()


def plant_params() -> dict[str, float]:
    """The fixture wire: the default Flexinol scaled to 0.1 mm x 15 cm (same stresses), its
    own measurement noise off (the position sensor adds its own)."""
    base = Plant.preset_params("flexinol_90c")
    area = (DIAMETER_M / base["diameter_m"]) ** 2
    return {
        "diameter_m": DIAMETER_M,
        "length_m": LENGTH_M,
        "spring_force_n": base["spring_force_n"] * area,
        "spring_k_n_per_m": base["spring_k_n_per_m"] * area * base["length_m"] / LENGTH_M,
        "h_ref_w_per_m2_k": base["h_ref_w_per_m2_k"]
        * (DIAMETER_M / base["diameter_m"]) ** (3 * base["h_exponent"] - 1),
        "max_current_a": 1.0,
        **dict.fromkeys(_NOISE, 0.0),
    }


def _quantise(duty: np.ndarray) -> np.ndarray:
    return np.round(np.clip(duty, 0.0, 1.0) * DUTY_STEPS) / DUTY_STEPS


def duty_profile(name: str, rng: np.random.Generator) -> np.ndarray:
    """The duty of a record, one value per millisecond."""
    duration = RECORDS[name][0]
    t = np.arange(round(duration / DUTY_DT_S)) * DUTY_DT_S
    if name == "major_loop":  # 1 s off, 6.5 s up, 1 s at the top, 6.5 s down, 1 s off
        up = np.clip((t - 1.0) / 6.5, 0.0, 1.0)
        down = np.clip((t - 8.5) / 6.5, 0.0, 1.0)
        duty = DUTY_MAX * (up - down)
    elif name.startswith("step_"):  # 1 s off, 3.5 s at the level, off again
        level = {"step_1": 0.22, "step_2": 0.26, "step_3": DUTY_MAX}[name]
        duty = np.where((t >= 1.0) & (t < 4.5), level, 0.0)
    else:  # random levels, each held 0.3-1.5 s
        duty = np.zeros_like(t)
        k = round(1.0 / DUTY_DT_S)
        while k < t.size:
            hold = round(rng.uniform(0.3, 1.5) / DUTY_DT_S)
            duty[k : k + hold] = rng.uniform(0.0, DUTY_MAX)
            k += hold
    return _quantise(duty)


@dataclass
class Recording:
    """One record as the two loggers wrote it, and the truth behind it."""

    name: str
    t_duty: np.ndarray
    duty: np.ndarray
    t_pos_ms: np.ndarray
    position_mm: np.ndarray
    #: The plant's true strain at the position samples (on the driver's clock: `t_true`).
    t_true: np.ndarray
    strain_true: np.ndarray
    #: The position's zero of this record and its drift (m).
    x0_m: float
    drift_m: np.ndarray


def record(name: str, rng: np.random.Generator) -> Recording:
    """Drive a fresh plant (a wire at rest) with the record's duty and log it."""
    duty = duty_profile(name, rng)
    plant = Plant(params=plant_params(), seed=SEED)
    r = plant.step(0.0, 0.0)["resistance_true_ohm"]
    strain = np.empty(duty.size)
    for k, d in enumerate(duty):
        # TEMPORARY (see the module doc): the duty as the current that delivers its power.
        current = SUPPLY_V * np.sqrt(d) / r  # I = sqrt(P / R), P = D Vs^2 / R
        s = plant.step(float(current), DUTY_DT_S)
        r = float(s["resistance_true_ohm"])
        strain[k] = s["strain_true"]
    t_duty = np.arange(duty.size) * DUTY_DT_S
    # Sample k's strain is the wire after step k, at (k + 1) ms; the sensor samples at 5 ms +
    # 10 ms j on the driver's clock.
    every = round(POSITION_DT_S / DUTY_DT_S)
    idx = np.arange(every // 2 - 1, duty.size, every)
    t_true = (idx + 1) * DUTY_DT_S
    x0 = rng.uniform(0.010, 0.014)
    drift = 2e-5 * t_true / 10.0 + 5e-6 * np.sin(2 * np.pi * t_true / 30.0)
    x = x0 - LENGTH_M * strain[idx] + drift + rng.normal(0.0, POSITION_NOISE_M, idx.size)
    x = np.round(x / POSITION_QUANTUM_M) * POSITION_QUANTUM_M
    position_mm = np.round(x * 1e3, 3)
    if name == "step_2":  # the sensor drops out for 0.2 s
        gap = (t_true >= 5.0) & (t_true < 5.2)
        position_mm[gap] = np.nan
    t_pos_ms = np.round((t_true - POSITION_CLOCK_LAG_S) * 1e3).astype(np.int64)
    return Recording(name, t_duty, duty, t_pos_ms, position_mm, t_true, strain[idx], x0, drift)


def recordings(seed: int = SEED) -> list[Recording]:
    """Every record, in order, from one seeded generator."""
    rng = np.random.default_rng(seed)
    return [record(name, rng) for name in RECORDS]


def _csv(path: Path, header: str, rows: list[str]) -> None:
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")


def write_csv(rec: Recording, folder: Path) -> None:
    """The two loggers' CSV files of a record."""
    folder.mkdir(parents=True, exist_ok=True)
    _csv(
        folder / f"{rec.name}_duty.csv",
        "t_s,duty",
        [f"{t:.3f},{d:.6g}" for t, d in zip(rec.t_duty, rec.duty, strict=True)],
    )
    _csv(
        folder / f"{rec.name}_position.csv",
        "t_ms,position_mm",
        [
            f"{t},{'nan' if np.isnan(x) else f'{x:.3f}'}"
            for t, x in zip(rec.t_pos_ms, rec.position_mm, strict=True)
        ],
    )


def write_mat(recs: list[Recording], path: Path) -> None:
    """One MAT (v5) file, a struct per record: t_duty (s), duty, t_pos (ms), pos_mm."""
    from scipy.io import savemat

    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        r.name: {
            "t_duty": r.t_duty,
            "duty": r.duty,
            "t_pos": r.t_pos_ms.astype(np.float64),
            "pos_mm": r.position_mm,
        }
        for r in recs
    }
    with open(path, "wb") as f:  # savemat's header carries a date: written by hand instead
        savemat(f, data, do_compression=True, oned_as="column")
    raw = bytearray(path.read_bytes())
    raw[:116] = b"MATLAB 5.0 MAT-file, smactl bench fixture".ljust(116)
    path.write_bytes(bytes(raw))


def _mapping(title: str, top: str, time: str, input_keys: str, output_keys: str) -> str:
    """A mapping of the fixtures: the keys both share plus each format's columns."""
    return f"""\
# smactl import mapping of the bench fixtures, {title} (tests/data/bench)
period_s = 0.03
actuator = "wire"
{top}
[time]
{time}unit = "s"

[input]
{input_keys}
kind = "pwm"
unit = "fraction"
supply_v = {SUPPLY_V}

[output]
{output_keys}
quantity = "position"
unit = "mm"
sign = -1                 # the slider moves up as the wire contracts
gauge_length_m = {LENGTH_M}
zero = "first"            # each record's own zero: the wire at rest...
zero_strain = 0.0447      # ...is this strain (the cold wire's)
clock_offset_s = {POSITION_CLOCK_LAG_S}    # the position logger's clock started later
max_gap_s = 0.025         # 2.5 of its 10 ms intervals
"""


def _records(lines: Callable[[str], str]) -> str:
    """The `[[record]]` tables, each with the format's own `lines` for it."""
    out = ""
    for name, (_, held_out) in RECORDS.items():
        out += f'\n[[record]]\nname = "{name}"\n' + ("held_out = true\n" if held_out else "")
        out += lines(name)
    return out


def mapping_csv() -> str:
    """The mapping of the CSV files: two files per record (one per logger)."""
    return _mapping(
        "CSV",
        "",
        'column = "t_s"\n',
        'column = "duty"',
        'column = "position_mm"\ntime = "t_ms"             # its own time column\ntime_unit = "ms"',
    ) + _records(
        lambda name: (
            f'file = "csv/{name}_duty.csv"\n[record.output]\nfile = "csv/{name}_position.csv"\n'
        )
    )


def mapping_mat() -> str:
    """The mapping of the MAT file: one struct per record."""
    return _mapping(
        "MAT",
        'file = "mat/bench.mat"\n',
        "",
        'column = "duty"\ntime = "t_duty"',
        'column = "pos_mm"\ntime = "t_pos"\ntime_unit = "ms"',
    ) + _records(lambda name: f'group = "{name}"\n')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder (default: this one)")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args()
    recs = recordings(args.seed)
    for r in recs:
        write_csv(r, args.out / "csv")
    write_mat(recs, args.out / "mat" / "bench.mat")
    (args.out / "bench_csv.toml").write_text(mapping_csv(), encoding="utf-8")
    (args.out / "bench_mat.toml").write_text(mapping_mat(), encoding="utf-8")
    total = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    print(f"{len(recs)} records written to {args.out} ({total / 1e3:.0f} kB in all)")


if __name__ == "__main__":
    main()
