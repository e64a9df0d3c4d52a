"""Figures (PNG, matplotlib's Agg canvas, no display needed) and the metrics beside the thesis's
numbers (section 3.5) for the sensing experiments."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

#: The thesis's figures (section 3.5) and its fitted T (section 3.4.2).
THESIS: dict[str, Any] = {
    "gauge_factor": 3.56,
    "rms_x_n": 0.027,
    "rms_y_n": 0.031,
    "tip_rms_n": 0.032,
    "resolution_n": 0.055,
    "drift_x_500s_n": 0.091,
    "drift_y_500s_n": -0.076,
    "t": [
        [35.9399, -40.3963, -11.4245, 12.7828],
        [-10.5195, 11.8238, -36.3261, 40.6450],
    ],
}


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def figure_gauge_factor(m: dict[str, Any], path: Path) -> Path:
    """dR/R0 against strain for all cycles with the fit (Figure 3.8)."""
    s = m["series"]
    eps = np.asarray(s["strain"])
    y = np.asarray(s["resistance_ohm"]) / m["r0_ohm"] - 1
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    ax.plot(100 * eps, 100 * y, ".", ms=1, alpha=0.4, label="5 cycles")
    e = np.linspace(0, eps.max(), 2)
    ax.plot(
        100 * e,
        100 * (m["gauge_factor"] * e + m["intercept"]),
        "k-",
        lw=1,
        label=f"fit: GF = {m['gauge_factor']:.3f}",
    )
    ax.set_xlabel("strain (%)")
    ax.set_ylabel("dR/R0 (%)")
    ax.set_title(
        f"Gauge factor {m['gauge_factor']:.3f} [{m['ci95'][0]:.3f}, {m['ci95'][1]:.3f}]; "
        f"hysteresis {100 * m['hysteresis_fs']:.2f} % FS, "
        f"linearity {100 * m['linearity_fs']:.2f} % FS",
        fontsize=8,
    )
    ax.legend()
    return _save(fig, path)


def figure_forces(m: dict[str, Any], path: Path, title: str) -> Path:
    """Reference F/T against Nitinol force over time, x and y (Figure 3.9)."""
    s = m["series"]
    t = np.asarray(s["t"])
    ref, meas = np.asarray(s["reference_n"]), np.asarray(s["measured_n"])
    fig = Figure(figsize=(8, 5))
    axes = fig.subplots(2, 1, sharex=True)
    for j, (ax, name) in enumerate(zip(axes, "xy", strict=True)):
        ax.plot(t, ref[:, j], lw=0.8, label="reference F/T")
        ax.plot(t, meas[:, j], lw=0.8, alpha=0.8, label="Nitinol sensors")
        ax.set_ylabel(f"F{name} (N)")
        rms = math.sqrt(float(np.mean((meas[:, j] - ref[:, j]) ** 2)))
        ax.set_title(f"{title}: RMS error {1000 * rms:.1f} mN", fontsize=9)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("t (s)")
    return _save(fig, path)


def figure_orientations(m: dict[str, Any], path: Path) -> Path:
    """Resultant measured force against the hung weight's, per orientation (Figure 3.10)."""
    s = m["series"]
    sel = np.asarray(s["settled"]) & (np.asarray(s["orientation"]) >= 0)
    meas = np.hypot(*np.asarray(s["measured_n"])[sel].T)
    app = np.hypot(*np.asarray(s["applied_n"])[sel].T)
    o = np.asarray(s["orientation"])[sel]
    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    for k in sorted(set(o.tolist())):
        mk = o == k
        ax.plot(app[mk], meas[mk], ".", ms=2, label=f"orientation {k + 1}")
    lim = [0, max(app.max(), meas.max()) * 1.05]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set_xlabel("applied force (N)")
    ax.set_ylabel("measured resultant (N)")
    ax.set_title(f"Hung weights: RMS error {1000 * m['rms_resultant_n']:.1f} mN", fontsize=9)
    ax.legend(fontsize=7, markerscale=4)
    return _save(fig, path)


def figure_resolution(m: dict[str, Any], path: Path) -> Path:
    """The 0-50 g staircase (Figure 3.11)."""
    s = m["series"]
    t = np.asarray(s["t"])
    meas, app = np.asarray(s["measured_n"]), np.asarray(s["applied_n"])
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.plot(t, np.hypot(*meas.T), lw=0.6, label="measured resultant")
    ax.plot(t, np.hypot(*np.nan_to_num(app).T), "k-", lw=0.8, label="applied")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(
        f"Resolution (worst peak-to-peak at constant load) {1000 * m['resolution_n']:.1f} mN; "
        f"{m['steps_resolved']}/{m['steps']} 5 g steps resolved",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    return _save(fig, path)


def figure_drift(cold: dict[str, Any], warm: dict[str, Any] | None, path: Path) -> Path:
    """1 s means of the no-load force after switch-on, uncompensated and compensated, and after
    warm-up (Figure 3.12)."""
    fig = Figure(figsize=(8, 5))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (m, title) in zip(
        axes, [(cold, "after switch-on"), (warm, "after 20 min")], strict=True
    ):
        if m is None:
            ax.set_visible(False)
            continue
        for key, style in (("uncompensated", "-"), ("compensated", "--")):
            if key not in m:
                continue
            d = m[key]
            tt = np.asarray(d["series_t"])
            yy = 1000 * np.asarray(d["series_n"])
            ax.plot(tt, yy[:, 0], style, lw=1, label=f"Fx {key}")
            ax.plot(tt, yy[:, 1], style, lw=1, label=f"Fy {key}")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("drift of 1 s means (mN)")
    return _save(fig, path)


def figures(results: dict[str, dict[str, Any]], out_dir: Path) -> dict[str, str]:
    """Every figure the results allow, as `sensing-*.png` in `out_dir`; name -> file."""
    out_dir.mkdir(parents=True, exist_ok=True)
    made: dict[str, str] = {}
    if "gauge_factor" in results:
        made["gauge_factor"] = figure_gauge_factor(
            results["gauge_factor"], out_dir / "sensing-gauge-factor.png"
        ).name
    for key, title in (("calibration", "Calibration fit"), ("validation", "Validation")):
        if key in results:
            made[key] = figure_forces(results[key], out_dir / f"sensing-{key}.png", title).name
    if "orientations" in results:
        made["orientations"] = figure_orientations(
            results["orientations"], out_dir / "sensing-orientations.png"
        ).name
    if "resolution" in results:
        made["resolution"] = figure_resolution(
            results["resolution"], out_dir / "sensing-resolution.png"
        ).name
    if "drift_switch_on" in results:
        made["drift"] = figure_drift(
            results["drift_switch_on"], results.get("drift_warm"), out_dir / "sensing-drift.png"
        ).name
    return made


def summary(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The headline numbers, named like THESIS's keys, from the per-experiment results."""
    s: dict[str, Any] = {}
    if "gauge_factor" in results:
        g = results["gauge_factor"]
        s["gauge_factor"] = g["gauge_factor"]
        s["gauge_factor_ci95"] = g["ci95"]
        s["hysteresis_fs"] = g["hysteresis_fs"]
        s["linearity_fs"] = g["linearity_fs"]
    if "calibration" in results:
        c = results["calibration"]
        s["t"] = c["t"]
        s["condition_number"] = c["condition_number"]
        if "recovery" in c:
            s["t_recovery_max_abs_z"] = c["recovery"]["max_abs_z"]
            s["t_recovery_chi2_8dof"] = c["recovery"]["chi2_8dof"]
    if "validation" in results:
        s["rms_x_n"], s["rms_y_n"] = results["validation"]["rms_n"]
    if "orientations" in results:
        s["tip_rms_n"] = results["orientations"]["rms_resultant_n"]
    if "resolution" in results:
        s["resolution_n"] = results["resolution"]["resolution_n"]
    if "drift_switch_on" in results:
        d = results["drift_switch_on"]
        s["drift_x_500s_n"], s["drift_y_500s_n"] = d["uncompensated"]["drift_n"]
        if "compensated" in d:
            s["drift_compensated_x_500s_n"], s["drift_compensated_y_500s_n"] = d["compensated"][
                "drift_n"
            ]
            s["drift_reduction_500s"] = d["reduction_at_s"]
            s["drift_reduction_max"] = d["reduction_max"]
    if "drift_warm" in results:
        s["drift_warm_x_500s_n"], s["drift_warm_y_500s_n"] = results["drift_warm"]["uncompensated"][
            "drift_n"
        ]
    return s


def _mn(v: float) -> str:
    return f"{1000 * v:.1f} mN"


def markdown(s: dict[str, Any], figs: dict[str, str] | None = None) -> str:
    """The sensing section of a report: the measured figures beside the thesis's."""
    rows = []

    def row(what: str, key: str, fmt: Any, thesis: str, note: str = "") -> None:
        if key in s:
            rows.append(f"| {what} | {fmt(s[key])} | {thesis} | {note} |")

    row(
        "gauge factor (3.3)",
        "gauge_factor",
        lambda v: f"{v:.3f}",
        "3.56",
        "95 % CI {:.3f}-{:.3f}".format(*s["gauge_factor_ci95"]) if "gauge_factor_ci95" in s else "",
    )
    row(
        "hysteresis / linearity",
        "hysteresis_fs",
        lambda v: f"{100 * v:.2f} % / {100 * s['linearity_fs']:.2f} % FS",
        "negligible / linear",
    )
    row("force RMS x (validation)", "rms_x_n", _mn, "27 mN")
    row("force RMS y (validation)", "rms_y_n", _mn, "31 mN")
    row("tip force RMS, 6 orientations", "tip_rms_n", _mn, "32 mN")
    row("resolution (peak-to-peak)", "resolution_n", _mn, "55 mN")
    row("drift x after 500 s, uncompensated", "drift_x_500s_n", _mn, "91 mN")
    row("drift y after 500 s, uncompensated", "drift_y_500s_n", _mn, "-76 mN")
    for i, axis in enumerate("xy"):
        row(
            f"drift {axis} after 500 s, compensated",
            f"drift_compensated_{axis}_500s_n",
            _mn,
            "-",
            "reduction {:.0f}x".format(s["drift_reduction_500s"][i])
            if "drift_reduction_500s" in s
            else "",
        )
    row(
        "drift x / y after warm-up",
        "drift_warm_x_500s_n",
        lambda v: f"{_mn(v)} / {_mn(s['drift_warm_y_500s_n'])}",
        "almost negligible",
    )
    row(
        "T recovery, largest error",
        "t_recovery_max_abs_z",
        lambda v: f"{v:.2f} SE",
        "-",
        "chi2(8) = {:.1f}".format(s.get("t_recovery_chi2_8dof", math.nan)),
    )
    lines = [
        "## Nitinol force sensing (Chapter 3)",
        "",
        "| what | measured (simulated shaft) | thesis | note |",
        "| --- | --- | --- | --- |",
        *rows,
        "",
    ]
    if "t" in s:
        lines += ["Fitted T (N/V) beside the thesis's:", "", "```"]
        for name, t in (("fitted", s["t"]), ("thesis", THESIS["t"])):
            for i, r in enumerate(t):
                lines.append(
                    f"{name if i == 0 else '':8s} [" + ", ".join(f"{v:9.4f}" for v in r) + "]"
                )
        lines += ["```", ""]
    for name, f in (figs or {}).items():
        lines.append(f"![{name}]({f})")
    return "\n".join(lines) + "\n"
