"""Plain NumPy reference of the hot path's equations, for cross-checking the Rust core.

Written for clarity, not speed: each function follows the thesis's equation it names. The tests
hold `smactl._core` to these on random cases (deterministic functions to 1e-9 relative).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# ---- thermal (2.18), (2.19), (2.38) ------------------------------------------------------


@dataclass(frozen=True)
class Thermal:
    """Table 2.1 of the thesis; temperatures in Celsius, SI otherwise (mass in grams)."""

    mass_g: float = 0.03166
    cp_j_per_g_k: float = 0.8368
    length_m: float = 0.1
    diameter_m: float = 0.254e-3
    ambient_c: float = 21.0
    h0: float = 55.0
    h2: float = 6e-5
    resistance_ohm: float = 2.0
    latent_heat_j_per_g: float = 0.0
    #: The driver: "current" (u in A), "voltage" (V), "pwm" (a duty of `supply_v`), "power" (W).
    input: str = "current"
    supply_v: float = 0.0

    def power(self, u: float, r: float) -> float:
        """Electrical power the input u delivers into r: I^2 R, V^2 / R, D Vs^2 / R, or u."""
        if self.input == "current":
            return u * u * r
        if self.input == "voltage":
            return u * u / r
        if self.input == "pwm":
            return u * self.supply_v**2 / r
        if self.input == "power":
            return u
        raise ValueError(f"input {self.input!r}")

    def dpower_du(self, u: float, r: float) -> float:
        """dP/du of `power`."""
        if self.input == "current":
            return 2.0 * u * r
        if self.input == "voltage":
            return 2.0 * u / r
        return self.supply_v**2 / r if self.input == "pwm" else 1.0

    def input_for_power(self, p: float, r: float) -> float:
        """The input u >= 0 that delivers p into r (0 for p <= 0 or r <= 0)."""
        if p <= 0.0 or r <= 0.0:
            return 0.0
        if self.input == "current":
            return math.sqrt(p / r)
        if self.input == "voltage":
            return math.sqrt(p * r)
        return p * r / self.supply_v**2 if self.input == "pwm" else p

    def latent_factor(self, dt_free: float, dy: float, span: float) -> float:
        """Share 1/(1+g) of a heat-only step kept while the strain moves by dy over a
        cold-to-hot span (core: `ThermalParams::latent_factor`, g capped at 50)."""
        if self.latent_heat_j_per_g <= 0.0 or dt_free == 0.0 or span == 0.0:
            return 1.0
        g = self.latent_heat_j_per_g / self.cp_j_per_g_k * (-dy / span) / dt_free
        if math.isfinite(g) and g > 0.0:
            return 1.0 / (1.0 + min(g, 50.0))
        return 1.0

    def derivative(self, t: float, u: float, r: float) -> float:
        """dT/dt of (2.18) with h = h0 + h2 T^2 (2.19) and loss h (pi d) l (T - T_a)."""
        h = self.h0 + self.h2 * t**2
        area = np.pi * self.diameter_m * self.length_m
        heat_capacity = self.mass_g * self.cp_j_per_g_k
        return float((self.power(u, r) - h * area * (t - self.ambient_c)) / heat_capacity)

    def step(self, t: float, u: float, r: float, ts: float) -> float:
        """Forward-Euler step (2.38)."""
        return t + ts * self.derivative(t, u, r)


# ---- FOR-curve network (2.15)-(2.17) -----------------------------------------------------


def logsig(n: ArrayLike) -> Array:
    """MATLAB's logsig, 1 / (1 + exp(-n))."""
    n = np.asarray(n, dtype=float)
    e = np.exp(-np.abs(n))
    return np.where(n >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def mlp_value(w: ArrayLike, t: ArrayLike) -> Array:
    """y = lw1 s(iw1 T + ib1) + lw2 s(iw2 T + ib2) + b, w = [iw1, iw2, ib1, ib2, lw1, lw2, b]."""
    w = np.asarray(w, dtype=float)
    t = np.asarray(t, dtype=float)
    return w[4] * logsig(w[0] * t + w[2]) + w[5] * logsig(w[1] * t + w[3]) + w[6]


def mlp_slope(w: ArrayLike, t: ArrayLike) -> Array:
    """dy/dT of the network."""
    w = np.asarray(w, dtype=float)
    s1 = logsig(w[0] * np.asarray(t) + w[2])
    s2 = logsig(w[1] * np.asarray(t) + w[3])
    return w[4] * w[0] * s1 * (1 - s1) + w[5] * w[1] * s2 * (1 - s2)


def mlp_grad(w: ArrayLike, t: float) -> Array:
    """dy/dw of the network at one temperature, in the weight layout."""
    w = np.asarray(w, dtype=float)
    s1 = float(logsig(w[0] * t + w[2]))
    s2 = float(logsig(w[1] * t + w[3]))
    d1, d2 = s1 * (1 - s1), s2 * (1 - s2)
    return np.array([w[4] * d1 * t, w[5] * d2 * t, w[4] * d1, w[5] * d2, s1, s2, 1.0])


# ---- preisach: neural Preisach model (2.20)-(2.22) ---------------------------------------


@dataclass
class _Ext:
    """An extremum (T, y) and, if created inside a prediction, its derivatives wrt U."""

    t: float
    y: float
    dt: Array | None = None
    dy: Array | None = None


@dataclass
class _Mem:
    """The hysteresis memory: base direction ("heating"/"cooling"), stack, running extremum."""

    base: str
    stack: list[_Ext]
    peak: _Ext
    overflows: int = 0

    @staticmethod
    def from_json(text: str) -> _Mem:
        d = json.loads(text)
        return _Mem(
            d["base"],
            [_Ext(e["t"], e["y"]) for e in d["stack"]],
            _Ext(d["peak"]["t"], d["peak"]["y"]),
            d["overflows"],
        )

    def copy(self) -> _Mem:
        return _Mem(self.base, list(self.stack), self.peak, self.overflows)

    def branch(self) -> str:
        """The branch flips once per stored extremum."""
        if len(self.stack) % 2 == 0:
            return self.base
        return "cooling" if self.base == "heating" else "heating"

    def reverse_and_wipe(self, t: float, eps: float, capacity: int) -> tuple[str, bool]:
        """Reversal at `t` (the running extremum stored; a full memory drops its innermost
        pair and counts it), then wiping-out: the branch `t` is on and whether it reversed."""
        branch = self.branch()
        reversed_ = t < self.peak.t - eps if branch == "heating" else t > self.peak.t + eps
        if reversed_:
            if len(self.stack) == capacity:
                del self.stack[-2:]
                self.overflows += 1
            self.stack.append(self.peak)
            branch = "cooling" if branch == "heating" else "heating"
        while len(self.stack) >= 2:
            guard = self.stack[-2].t
            if not (t > guard if branch == "heating" else t < guard):
                break
            del self.stack[-2:]
        return branch, reversed_

    def follow(self, t: float, y: float, branch: str, reversed_: bool) -> bool:
        """The running extremum moves to (t, y) after a reversal or further along `branch`;
        whether it moved."""
        moved = reversed_ or (t >= self.peak.t if branch == "heating" else t <= self.peak.t)
        if moved:
            self.peak = _Ext(t, y)
        return moved


def pair(levels: ArrayLike, t_mem: float) -> tuple[int, float, int, float]:
    """(2.22): the two curves nearest to T_mem and their weights; the end curve outside."""
    lv = np.asarray(levels, dtype=float)
    n = len(lv)
    if np.isnan(t_mem) or t_mem <= lv[0]:
        return 0, 1.0, 1, 0.0
    if t_mem >= lv[-1]:
        return n - 1, 1.0, n - 2, 0.0
    i = int(np.searchsorted(lv, t_mem, side="right")) - 1
    t1, t2 = lv[i], lv[i + 1]
    return i, (t2 - t_mem) / (t2 - t1), i + 1, (t_mem - t1) / (t2 - t1)


@dataclass
class Npm:
    """The NPM written plainly: heating follows FOA curves, cooling FOD curves, a branch that
    starts at (T_mem, y_mem) predicts y_mem + f(T) - f(T_mem), f interpolated by (2.21).
    The memory is a list of alternating extrema over a virtual bottom ('heating': the major
    ascending curve FOA[0]; 'cooling': the major descending curve FOD[-1])."""

    foa_levels: list[float]
    foa_weights: list[list[float]]
    fod_levels: list[float]
    fod_weights: list[list[float]]
    reversal_eps_c: float = 0.0
    capacity: int = 32

    def reset(self, t0: float) -> None:
        """Start on the major loop, heating."""
        self.mem = _Mem("heating", [], _Ext(t0, float(mlp_value(self.foa_weights[0], t0))))

    def _table(self, branch: str) -> tuple[list[float], list[list[float]]]:
        if branch == "heating":
            return self.foa_levels, self.foa_weights
        return self.fod_levels, self.fod_weights

    def active(self) -> tuple[str, tuple[int, float, int, float], _Ext | None]:
        """Branch, (i1, c1, i2, c2) and anchor (None on a major curve)."""
        b = self.mem.branch()
        if not self.mem.stack:
            n = len(self.fod_levels)
            major = (0, 1.0, 1, 0.0) if b == "heating" else (n - 1, 1.0, n - 2, 0.0)
            return b, major, None
        levels, _ = self._table(b)
        return b, pair(levels, self.mem.stack[-1].t), self.mem.stack[-1]

    def output(self, t: float) -> float:
        """(2.20)/(2.21) on the active branch."""
        b, (i1, c1, i2, c2), anchor = self.active()
        _, w = self._table(b)

        def f(x: float) -> float:
            return c1 * float(mlp_value(w[i1], x)) + c2 * float(mlp_value(w[i2], x))

        return f(t) if anchor is None else anchor.y + f(t) - f(anchor.t)

    def step(self, t: float) -> float:
        """Reversal, wiping-out, output, running extremum."""
        if not np.isfinite(t):
            return float("nan")
        b, reversed_ = self.mem.reverse_and_wipe(t, self.reversal_eps_c, self.capacity)
        y = self.output(t)
        self.mem.follow(t, y, b, reversed_)
        return y


# ---- classical (2.6)-(2.14) ----------------------------------------------------------------

CLASSICAL_CAPACITY = 64


class ClassicalPreisachRef:
    """The classical numerical Preisach model, written from (2.12) and (2.14) directly.

    `table[i][j] = f(L_i, L_j)`, `j <= i`. Same conventions as the core (crates/smactl-core,
    classical.rs): bilinear lookup on square cells, linear on the diagonal triangles; memory of
    alternating extrema `[a1, b1, a2, b2, ...]` with the wiping-out rule; the all-down output
    `f(L_0, L_0)` added as the offset; inputs clamped to the levels; NaN returns NaN and leaves
    the memory; a full memory drops its innermost (most recent) pair and counts it.
    """

    def __init__(self, levels: ArrayLike, table: list[list[float]]) -> None:
        self.levels = np.asarray(levels, dtype=float)
        self.table = [np.asarray(row, dtype=float) for row in table]
        self.reset(float(self.levels[0]))

    def reset(self, t0: float) -> None:
        """All relays down, then the input raised to t0 (the major ascending branch)."""
        self.extrema: list[float] = []
        self.input = float(np.clip(t0, self.levels[0], self.levels[-1]))
        self.overflows = 0

    def _cell(self, x: float) -> tuple[int, float]:
        n = len(self.levels)
        i = min(max(int(np.searchsorted(self.levels, x, side="right")) - 1, 0), n - 2)
        frac = (x - self.levels[i]) / (self.levels[i + 1] - self.levels[i])
        return i, min(max(frac, 0.0), 1.0)

    def lookup(self, alpha: float, beta: float) -> float:
        """f(alpha, beta): bilinear below the diagonal, linear on the diagonal triangle."""
        beta = min(beta, alpha)
        i, s = self._cell(alpha)
        j, r = self._cell(beta)
        f = self.table
        if j < i:
            return (1.0 - s) * ((1.0 - r) * f[i][j] + r * f[i][j + 1]) + s * (
                (1.0 - r) * f[i + 1][j] + r * f[i + 1][j + 1]
            )
        r = min(r, s)
        return float((1.0 - s) * f[i][i] + (s - r) * f[i + 1][i] + r * f[i + 1][i + 1])

    def output(self) -> float:
        """(2.12) when decreasing (odd number of extrema), (2.14) when increasing."""
        e, u = self.extrema, self.input
        y = float(self.table[0][0])
        beta_prev = float(self.levels[0])
        for k in range(len(e) // 2):
            a, b = e[2 * k], e[2 * k + 1]
            y += self.lookup(a, b) - self.lookup(a, beta_prev)
            beta_prev = b
        if len(e) % 2 == 1:
            a = e[-1]
            y += self.lookup(a, u) - self.lookup(a, beta_prev)
        else:
            y += self.lookup(u, u) - self.lookup(u, beta_prev)
        return y

    def _push(self, v: float) -> None:
        if len(self.extrema) >= CLASSICAL_CAPACITY:
            del self.extrema[-2:]
            self.overflows += 1
        self.extrema.append(v)

    def step(self, t: float) -> float:
        """Apply input t (wiping out dominated extrema) and return the output."""
        if np.isnan(t):
            return float("nan")
        lo, hi = float(self.levels[0]), float(self.levels[-1])
        t = min(max(float(t), lo), hi)
        e = self.extrema
        decreasing = len(e) % 2 == 1
        if (decreasing and t > self.input) or (not decreasing and t >= self.input):
            if decreasing:
                self._push(self.input)
            while len(e) >= 2 and t >= e[-2]:
                del e[-2:]
        else:
            if not decreasing:
                self._push(self.input)
            while e:
                beta_prev = e[-2] if len(e) >= 3 else lo
                if t > beta_prev:
                    break
                del e[-2:]
        self.input = t
        return self.output()


def classical_table_from_fods(
    levels: ArrayLike, curves: list[list[tuple[float, float]]]
) -> list[list[float]]:
    """Resample FOD curves to the beta grid: sort by (T, strain), average equal T, interpolate."""
    levels = np.asarray(levels, dtype=float)
    table = []
    for i, curve in enumerate(curves):
        pts = np.asarray(curve, dtype=float).reshape(-1, 2)
        order = np.lexsort((pts[:, 1], pts[:, 0]))
        t, y = pts[order, 0], pts[order, 1]
        xs: list[float] = []
        ys: list[float] = []
        k = 0
        while k < len(t):
            m = k
            total = 0.0
            while m < len(t) and t[m] == t[k]:
                total += y[m]
                m += 1
            xs.append(float(t[k]))
            ys.append(total / (m - k))
            k = m
        table.append([float(np.interp(b, xs, ys)) for b in levels[: i + 1]])
    return table


# ---- train (section 2.7.1) ---------------------------------------------------------------


def fold_scaling(
    v: ArrayLike, t_center: float, t_scale: float, y_center: float, y_scale: float
) -> Array:
    """Physical-unit weights of a network trained on x = (T - t_c)/t_s, z = (y - y_c)/y_s."""
    v = np.asarray(v, dtype=float)
    iw = v[:2] / t_scale
    return np.array(
        [
            iw[0],
            iw[1],
            v[2] - iw[0] * t_center,
            v[3] - iw[1] * t_center,
            y_scale * v[4],
            y_scale * v[5],
            y_scale * v[6] + y_center,
        ]
    )


def rms_residual(w: ArrayLike, t: ArrayLike, y: ArrayLike) -> float:
    """RMS of mlp_value(w, t) - y: the residual a FOR-curve fit reports."""
    r = mlp_value(w, np.asarray(t, dtype=float)) - np.asarray(y, dtype=float)
    return float(np.sqrt(np.mean(r**2)))


# ---- ekf: adaptive NPM, iterated EKF (2.23)-(2.33) ----------------------------------------
#
# The minimal NPM the update needs (_Ekf* names; the preisach section has the full one) and the
# ANPM written plainly with dense NumPy: the Joseph form as the product of full matrices.

_EKF_SCALE_POINTS = 33
_EKF_SCALE_FLOOR = 1e-8
#: Rounding the direction guard forgives (core: `ekf::WRONG_WAY_ROUNDING`).
_WRONG_WAY_ROUNDING = 1e-12
_EKF_CAPACITY = 32


class _EkfNpm:
    """NPM memory of extrema over the tables it is given (shared, so adaptation shows at once):
    heating follows FOA, cooling FOD; a branch anchored at (T_mem, y_mem) predicts
    y_mem + f(T) - f(T_mem) (2.20)."""

    def __init__(self, tables: dict[str, tuple[Array, Array]], reversal_eps_c: float) -> None:
        self.tables = tables
        self.eps = reversal_eps_c

    def init(self, t0: float) -> None:
        """The major loop at t0, heating."""
        if not np.isfinite(t0):
            t0 = float(self.tables["heating"][0][0])
        self.mem = _Mem("heating", [], _Ext(t0, float(mlp_value(self.tables["heating"][1][0], t0))))

    def active(self) -> tuple[str, tuple[int, float, int, float], _Ext | None]:
        b = self.mem.branch()
        levels = self.tables[b][0]
        if not self.mem.stack:
            n = len(levels)
            return b, ((0, 1.0, 1, 0.0) if b == "heating" else (n - 1, 1.0, n - 2, 0.0)), None
        return b, pair(levels, self.mem.stack[-1].t), self.mem.stack[-1]

    def step(self, t: float) -> float:
        if not np.isfinite(t):
            return float("nan")
        b, rev = self.mem.reverse_and_wipe(t, self.eps, _EKF_CAPACITY)
        branch, pair, anchor = self.active()
        w = self.tables[branch][1]
        y, _ = ekf_output_grad(np.concatenate([w[pair[0]], w[pair[2]]]), pair, anchor, t)
        self.mem.follow(t, y, b, rev)
        return y


def ekf_output_grad(
    w: Array, pair: tuple[int, float, int, float], anchor: _Ext | None, t: float
) -> tuple[float, Array]:
    """(2.24)/(2.33): the active branch's output with pair weights w = [W_c1; W_c2] and dy/dw."""
    _, c1, _, c2 = pair
    w1, w2 = w[:7], w[7:]
    y = c1 * float(mlp_value(w1, t)) + c2 * float(mlp_value(w2, t))
    g1, g2 = mlp_grad(w1, t), mlp_grad(w2, t)
    if anchor is not None:
        tm, ym = anchor.t, anchor.y
        y += ym - (c1 * float(mlp_value(w1, tm)) + c2 * float(mlp_value(w2, tm)))
        g1 = g1 - mlp_grad(w1, tm)
        g2 = g2 - mlp_grad(w2, tm)
    return y, np.concatenate([c1 * g1, c2 * g2])


def ekf_scales(levels: Array, weights: Array, scaling: str) -> Array:
    """The metric S per curve: ones, or 1 / mean_T (df/dw)^2 over the table's level range."""
    if scaling == "identity":
        return np.ones_like(weights)
    ts = np.linspace(levels[0], levels[-1], _EKF_SCALE_POINTS)
    out = []
    for w in weights:
        f = np.mean([mlp_grad(w, t) ** 2 for t in ts], axis=0)
        out.append(1.0 / np.maximum(f, _EKF_SCALE_FLOOR))
    return np.array(out)


class AnpmReference:
    """The adaptive NPM: tables adapted by the iterated EKF (2.25)-(2.32) on the active pair,
    per-curve covariance blocks, the guards and the divergence test, as in smactl-core's ekf."""

    def __init__(
        self,
        foa_levels: ArrayLike,
        foa_weights: ArrayLike,
        fod_levels: ArrayLike,
        fod_weights: ArrayLike,
        settings: dict,
        reversal_eps_c: float = 0.0,
    ) -> None:
        self.s = dict(settings)
        lv = {"heating": np.asarray(foa_levels, float), "cooling": np.asarray(fod_levels, float)}
        wt = {"heating": np.array(foa_weights, float), "cooling": np.array(fod_weights, float)}
        self.tables = {b: (lv[b], wt[b]) for b in lv}
        self.offline = {b: wt[b].copy() for b in wt}
        self.scale = {b: ekf_scales(lv[b], wt[b], self.s["scaling"]) for b in wt}
        self.cov = {b: [np.diag(self.s["p0"] * sc) for sc in self.scale[b]] for b in wt}
        self.p = np.zeros((14, 14))
        self.key: tuple[str, int, int] | None = None
        self.ms_adapted = self.ms_offline = 0.0
        self.samples = self.consecutive = 0
        self.diverged = False
        self.mem = _EkfNpm(self.tables, reversal_eps_c)
        self.mem.init(float(lv["heating"][0]))
        # Npm::major_direction: the major ascending curve from the lowest FOA level to the top.
        lo, hi = lv["heating"][0], lv["heating"][-1]
        span = mlp_value(wt["heating"][0], lo) - mlp_value(wt["heating"][0], hi)
        self.direction = -1.0 if span > 0 else 1.0

    def _block(self, b: str, i: int) -> Array:
        if self.key is not None and self.key[0] == b and self.key[1] == i:
            return self.p[:7, :7]
        if self.key is not None and self.key[0] == b and self.key[2] == i:
            return self.p[7:, 7:]
        return self.cov[b][i]

    def _pair_cov(self, key: tuple[str, int, int]) -> Array:
        if key == self.key:
            return self.p.copy()
        p = np.zeros((14, 14))
        p[:7, :7] = self._block(key[0], key[1])
        p[7:, 7:] = self._block(key[0], key[2])
        return p

    def step(self, t: float, y_meas: float) -> dict:
        """NPM step, update, and after an accepted update the anchor refresh (step again)."""
        y = self.mem.step(t)
        r = self.update(t, y_meas)
        if r["status"] == "updated":
            self.mem.step(t)
        r["y_step"] = y
        return r

    def _reject(self, reason: str, out: dict) -> dict:
        # The curve band and the direction are designed limits, not divergence (as in the core).
        if reason not in ("curve_deviation", "wrong_way"):
            self.consecutive += 1
            if self.consecutive >= self.s["max_consecutive_rejections"]:
                self.diverged = True
        out.update(status="rejected", reason=reason, diverged=self.diverged)
        return out

    def update(self, t: float, y: float) -> dict:
        """(2.25)-(2.32) on the active pair of the current memory, with the guards."""
        s = self.s
        out = {"status": "updated", "reason": None, "innovation": float("nan")}
        out["innovation_post"] = float("nan")
        if not np.isfinite(t):
            return {**out, "status": "skipped", "reason": "non_finite_temperature"}
        if not np.isfinite(y):
            return {**out, "status": "skipped", "reason": "non_finite_measurement"}
        b, pair, anchor = self.mem.active()
        i1, c1, i2, c2 = pair
        key = (b, i1, i2)
        w_tab = self.tables[b][1]
        w0 = np.concatenate([w_tab[i1], w_tab[i2]])
        w_off = np.concatenate([self.offline[b][i1], self.offline[b][i2]])
        y_pred, _ = ekf_output_grad(w0, pair, anchor, t)
        e = y - y_pred
        out["innovation"] = e
        if not np.isfinite(e):
            return self._reject("non_finite_innovation", out)
        if abs(e) > s["max_innovation"]:
            return self._reject("innovation_too_large", out)
        mask = np.array([1.0 if c1 > 0 else 0.0] * 7 + [1.0 if c2 > 0 else 0.0] * 7)
        metric = np.concatenate([self.scale[b][i1], self.scale[b][i2]])
        keep = 1.0 - s["pull"]
        w = w0.copy()
        p = self._pair_cov(key)
        if s["pull"] > 0:
            w = np.where(mask > 0, w_off + keep * (w0 - w_off), w0)
            f = np.where(mask > 0, keep, 1.0)
            p = p * np.outer(f, f)
        p = p + np.diag(s["q"] * metric * mask)
        before = e
        for i in range(s["iterations"]):
            y_i, h = ekf_output_grad(w, pair, anchor, t)
            if i == 0:
                before = y - y_i
                out["residual_before"] = float(before)
            var = h @ p @ h + s["r"]
            if not (np.isfinite(var) and var > 0):
                return self._reject("innovation_variance", out)
            k = mask * (p @ h) / var
            w = w + k * (y - y_i)
            a = np.eye(14) - np.outer(k, h)
            p = a @ p @ a.T + s["r"] * np.outer(k, k)
            p = 0.5 * (p + p.T)
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(p))):
                return self._reject("non_finite", out)
        post = y - ekf_output_grad(w, pair, anchor, t)[0]
        out["innovation_post"] = post
        if not np.isfinite(post):
            return self._reject("non_finite", out)
        if np.any(np.abs(w) > s["max_weight_abs"]):
            return self._reject("weight_bound", out)
        if np.any(np.abs(w - w0) > s["max_weight_step"] * np.sqrt(metric)):
            return self._reject("weight_step", out)
        if abs(post) > s["max_post_ratio"] * abs(before) + s["post_slack"]:
            return self._reject("post_fit_worse", out)
        if s["max_curve_dev"] is not None:
            levels = self.tables[b][0]
            grid = np.linspace(levels[0], levels[-1], s["curve_dev_points"])
            ts = np.append(grid, [t, t if anchor is None else anchor.t])
            dev = 0.0
            for used, sl in ((c1 > 0, slice(0, 7)), (c2 > 0, slice(7, 14))):
                if used:
                    d = np.abs(mlp_value(w[sl], ts) - mlp_value(w_off[sl], ts))
                    dev = max(dev, float(np.max(d)))
            if dev > s["max_curve_dev"]:
                return self._reject("curve_deviation", out)
        if s.get("max_wrong_way") is not None and anchor is not None:
            sign = math.copysign(1.0, t - anchor.t)  # f64::signum
            before, after = (-self.direction * (v - anchor.y) * sign for v in (y - e, y - post))
            out["wrong_way_after"] = after  # for the tests' tie check at the guard
            if after > s["max_wrong_way"] and after > before + _WRONG_WAY_ROUNDING:
                return self._reject("wrong_way", out)
        cap = s["p_max"] * metric
        d = np.where(np.diag(p) > cap, np.sqrt(cap / np.diag(p)), 1.0)
        p = p * np.outer(d, d)
        # Commit: the old pair's blocks back to their curves, then P, key and weights.
        if self.key is not None and self.key != key:
            ob, o1, o2 = self.key
            self.cov[ob][o1] = self.p[:7, :7].copy()
            self.cov[ob][o2] = self.p[7:, 7:].copy()
        self.p, self.key = p, key
        w_tab[i1] = w[:7]
        w_tab[i2] = w[7:]
        # Divergence: running mean squares of the adapted and the offline one-step errors.
        y_off, _ = ekf_output_grad(w_off, pair, anchor, t)
        alpha = 1.0 / s["divergence_window"]
        self.ms_adapted += alpha * (e * e - self.ms_adapted)
        self.ms_offline += alpha * ((y - y_off) ** 2 - self.ms_offline)
        self.samples += 1
        self.consecutive = 0
        ra, ro = np.sqrt(self.ms_adapted), np.sqrt(self.ms_offline)
        if (
            self.samples >= s["divergence_window"]
            and ra > s["divergence_ratio"] * ro
            and ra > s["divergence_floor"]
        ):
            self.diverged = True
        out.update(p_trace=float(np.trace(p)), diverged=self.diverged)
        return out


# ---- plant ----------------------------------------------------------------------------------
# The simulated wire of SPEC section 3 (crates/smactl-core/src/plant.rs), noise-free path: heat
# balance with latent heat, Preisach/Liang-Rogers hysteresis in the effective temperature
# u = T - (sigma - sigma_ref) / C, bias spring. Same algorithm step for step as the Rust code
# (docs/plant.md has the equations), so the two agree to rounding.

_STEFAN_BOLTZMANN = 5.670374419e-8
_KELVIN = 273.15
_T_RANGE_C = (-273.0, 1300.0)
_MEMORY_CAPACITY = 32


def _raised_cosine(u: float, lo: float, hi: float, sign: float) -> tuple[float, float]:
    """The transformation kinetics' raised cosine from `lo` to `hi` and its slope: rising 0 -> 1
    (`sign` 1, heating) or falling 1 -> 0 (`sign` -1, cooling), (1 - sign cos x) / 2 with
    x = pi (u - lo) / (hi - lo), flat outside [lo, hi]."""
    if u <= lo:
        return (1.0 - sign) / 2, 0.0
    if u >= hi:
        return (1.0 + sign) / 2, 0.0
    w = hi - lo
    x = math.pi * (u - lo) / w
    return 0.5 * (1.0 - sign * math.cos(x)), sign * 0.5 * math.pi / w * math.sin(x)


class PlantHysteresis:
    """Factorised Preisach model with Everett function F_A(alpha) G_M(beta).

    `values = [a_1, g_1, a_2, g_2, ...]` (a_k = F_A(max_k), g_k = G_M(min_k)), even length =
    rising. Saturation is canonical: full martensite is `[]`, full austenite `[1.0]`.
    """

    def __init__(self, p: dict[str, float], u: float) -> None:
        self.as_c, self.af_c = p["as_c"], p["af_c"]
        self.ms_c, self.mf_c = p["ms_c"], p["mf_c"]
        self.values: list[float] = []
        self.u = u
        self.austenite = self.heating(u)[0]
        self.overflows = 0

    def heating(self, u: float) -> tuple[float, float]:
        """F_A(u) = (1 - cos(pi (u - A_s) / (A_f - A_s))) / 2 and its slope."""
        return _raised_cosine(u, self.as_c, self.af_c, 1.0)

    def cooling(self, u: float) -> tuple[float, float]:
        """G_M(u) = (1 + cos(pi (u - M_f) / (M_s - M_f))) / 2 and its slope."""
        return _raised_cosine(u, self.mf_c, self.ms_c, -1.0)

    def rising(self) -> bool:
        return len(self.values) % 2 == 0

    def _g(self, j: int) -> float:
        return 1.0 if j == 0 else self.values[2 * j - 1]

    def _partial(self, j: int) -> float:
        s = 0.0
        for k in range(1, j + 1):
            s += self.values[2 * k - 2] * (self._g(k - 1) - self.values[2 * k - 1])
        return s

    def branch(self, u: float) -> tuple[float, float, int]:
        """(austenite fraction, df/du, surviving pairs) of the current branch at u."""
        if self.rising():
            x, dx = self.heating(u)
            j = len(self.values) // 2
            while j > 0 and x >= self.values[2 * j - 2]:
                j -= 1
            g = self._g(j)
            return self._partial(j) + x * g, dx * g, j
        y, dy = self.cooling(u)
        j = len(self.values) // 2
        while j > 0 and y >= self.values[2 * j - 1]:
            j -= 1
        a = self.values[2 * j]
        return self._partial(j) + a * (self._g(j) - y), -a * dy, j

    def _make_room(self) -> None:
        if len(self.values) < _MEMORY_CAPACITY:
            return
        self.overflows += 1
        del self.values[-2:]
        j = len(self.values) // 2
        if self.rising():
            self.austenite = self._partial(j) + self.heating(self.u)[0] * self._g(j)
        else:
            a = self.values[2 * j]
            self.austenite = self._partial(j) + a * (self._g(j) - self.cooling(self.u)[0])

    def reverse(self) -> None:
        if self.rising():
            x = self.heating(self.u)[0]
            if not self.values and x == 0.0:
                return
            self._make_room()
            self.values.append(x)
        else:
            y = self.cooling(self.u)[0]
            if self.values == [1.0] and y == 0.0:
                return
            self._make_room()
            self.values.append(y)

    def commit(self, u: float, f: float, level: int) -> None:
        if self.rising():
            if level == 0 and f == 1.0:
                self.values = [1.0]
            else:
                del self.values[2 * level :]
        elif level == 0 and f == 0.0:
            self.values = []
        else:
            del self.values[2 * level + 1 :]
        self.u = u
        self.austenite = f

    def orient(self, u: float) -> None:
        if (self.rising() and u < self.u) or (not self.rising() and u > self.u):
            self.reverse()

    def update(self, u: float) -> float:
        """Drives the hysteresis alone to effective temperature u."""
        self.orient(u)
        f, _, level = self.branch(u)
        self.commit(u, f, level)
        return self.austenite


class PlantModel:
    """Noise-free twin of `smactl._core.Plant`; `p` is `Plant.params()` (a dict)."""

    def __init__(self, p: dict[str, float]) -> None:
        self.p = dict(p)
        self.t = 0.0
        self.temperature_c = p["ambient_c"]
        self.spring_force_n = p["spring_force_n"]
        self.cooling_mean = 1.0
        self.current_a = 0.0
        self.events: list[tuple[float, str, float]] = []
        self.next_event = 0
        t0 = self.temperature_c
        self.hyst = PlantHysteresis(p, 0.0)
        u_m = self.effective_temperature(0.0, t0)
        self.hyst = PlantHysteresis(p, u_m)
        if self.hyst.austenite > 0.0:
            u_l = self.effective_temperature(1.0, t0)
            u, (f, _, level) = self._solve(t0, 0.0, u_l, u_m, 0.0)
            self.hyst.commit(u, f, level)

    # geometry
    def cross_section(self) -> float:
        return math.pi * self.p["diameter_m"] * self.p["diameter_m"] / 4.0

    def surface(self) -> float:
        return math.pi * self.p["diameter_m"] * self.p["length_m"]

    def heat_capacity(self) -> float:
        p = self.p
        return p["density_kg_m3"] * self.cross_section() * p["length_m"] * p["cp_j_per_kg_k"]

    # mechanics
    def stress(self, f: float, temp: float) -> tuple[float, float, float]:
        """(sigma, dsigma/df, dsigma/dT) from sigma A_0 = F_0 - k L_0 eps(sigma), >= 0."""
        p = self.p
        xi = 1.0 - f
        kl = p["spring_k_n_per_m"] * p["length_m"]
        e_a, e_m = p["e_austenite_pa"], p["e_martensite_pa"]
        a_a, a_m = p["alpha_austenite_per_k"], p["alpha_martensite_per_k"]
        e = e_a + xi * (e_m - e_a)
        alpha = a_a + xi * (a_m - a_a)
        dtemp = temp - p["reference_c"]
        num = self.spring_force_n - kl * (p["eps_l"] * xi + alpha * dtemp)
        den = self.cross_section() + kl / e
        sigma = num / den
        if sigma <= 0.0:
            return 0.0, 0.0, 0.0
        dnum = -kl * (p["eps_l"] + (a_m - a_a) * dtemp)
        dden = -kl * (e_m - e_a) / (e * e)
        dsig_dxi = (dnum * den - num * dden) / (den * den)
        return sigma, -dsig_dxi, -kl * alpha / den

    def strain(self, f: float, temp: float, sigma: float) -> float:
        """eps = sigma / E(xi) + eps_L xi + alpha(xi) (T - T_ref)."""
        p = self.p
        xi = 1.0 - f
        e = p["e_austenite_pa"] + xi * (p["e_martensite_pa"] - p["e_austenite_pa"])
        a_a, a_m = p["alpha_austenite_per_k"], p["alpha_martensite_per_k"]
        alpha = a_a + xi * (a_m - a_a)
        return sigma / e + p["eps_l"] * xi + alpha * (temp - p["reference_c"])

    def effective_temperature(self, f: float, temp: float) -> float:
        p = self.p
        return temp - (self.stress(f, temp)[0] - p["sigma_ref_pa"]) / p["cc_slope_pa_per_k"]

    def resistance(self, f: float, temp: float, strain: float) -> float:
        """R = rho(xi, T) L_0 (1 + eps)^2 / A_0."""
        p = self.p
        xi = 1.0 - f
        rho = (xi * p["rho_martensite_ohm_m"] + f * p["rho_austenite_ohm_m"]) * (
            1.0 + p["rho_temp_coeff_per_k"] * (temp - p["reference_c"])
        )
        stretch = 1.0 + strain
        return rho * p["length_m"] * stretch * stretch / self.cross_section()

    def heat_flow(self, current: float) -> float:
        """Joule heating minus convection (h_ref (|dT|/dT_ref)^n) and radiation, W."""
        p = self.p
        temp = self.temperature_c
        f = self.hyst.austenite
        sigma = self.stress(f, temp)[0]
        joule = current * current * self.resistance(f, temp, self.strain(f, temp, sigma))
        dt = temp - p["ambient_c"]
        a = self.surface()
        convection = (
            self.cooling_mean
            * p["h_ref_w_per_m2_k"]
            * a
            * dt
            * (abs(dt) / p["h_dt_ref_k"]) ** p["h_exponent"]
        )
        tk = temp + _KELVIN
        ta = p["ambient_c"] + _KELVIN
        t4, a4 = tk * tk * tk * tk, ta * ta * ta * ta  # as the Rust code multiplies
        radiation = p["emissivity"] * _STEFAN_BOLTZMANN * a * (t4 - a4)
        return joule - convection - radiation

    def _residual(
        self, u: float, t_free: float, f0: float, hc: float
    ) -> tuple[float, float, tuple[float, float, int]]:
        p = self.p
        f, slope, level = self.hyst.branch(u)
        temp = t_free - hc * (f - f0)
        sigma, d_df, d_dt = self.stress(f, temp)
        c = p["cc_slope_pa_per_k"]
        g = u - temp + (sigma - p["sigma_ref_pa"]) / c
        dtemp = -hc * slope
        dg = 1.0 - dtemp + (d_df * slope + d_dt * dtemp) / c
        return g, dg, (f, slope, level)

    def _solve(
        self, t_free: float, f0: float, u0: float, u1: float, hc: float
    ) -> tuple[float, tuple[float, float, int]]:
        lo, hi = (u0, u1) if u0 <= u1 else (u1, u0)
        g_lo, _, b_lo = self._residual(lo, t_free, f0, hc)
        if g_lo >= 0.0:
            return lo, b_lo
        g_hi, _, b_hi = self._residual(hi, t_free, f0, hc)
        if g_hi <= 0.0:
            return hi, b_hi
        u = 0.5 * (lo + hi)
        for _ in range(100):
            g, dg, _ = self._residual(u, t_free, f0, hc)
            if g == 0.0:
                break
            if g > 0.0:
                hi = u
            else:
                lo = u
            newton = u - g / dg
            nxt = newton if lo < newton < hi else 0.5 * (lo + hi)
            done = abs(nxt - u) <= 1e-12 or hi - lo <= 1e-12
            u = nxt
            if done:
                break
        return u, self._residual(u, t_free, f0, hc)[2]

    def _substep(self, current: float, h: float) -> None:
        p = self.p
        f0 = self.hyst.austenite
        u0 = self.hyst.u
        hc = p["latent_heat_j_per_kg"] / p["cp_j_per_kg_k"]
        t_free = self.temperature_c + h * self.heat_flow(current) / self.heat_capacity()
        t_free = min(max(t_free, _T_RANGE_C[0]), _T_RANGE_C[1])
        u_free = self.effective_temperature(f0, t_free)
        self.hyst.orient(u_free)
        f, _, level = self.hyst.branch(u_free)
        if f == f0:
            self.hyst.commit(u_free, f, level)
            self.temperature_c = t_free
            return
        u, (f, _, level) = self._solve(t_free, f0, u0, u_free, hc)
        self.temperature_c = min(max(t_free - hc * (f - f0), _T_RANGE_C[0]), _T_RANGE_C[1])
        self.hyst.commit(u, f, level)

    def schedule_cooling(self, t: float, factor: float) -> None:
        """A steady cooling multiplier from time t (the noise-free path has no fluctuation)."""
        self._schedule(t, "cooling", factor)

    def schedule_load(self, t: float, delta_n: float) -> None:
        """A change of the spring pre-tension from time t."""
        self._schedule(t, "load", delta_n)

    def _schedule(self, t: float, kind: str, value: float) -> None:
        pos = len(self.events)
        for i in range(self.next_event, len(self.events)):
            if self.events[i][0] > t:
                pos = i
                break
        self.events.insert(pos, (t, kind, value))

    def _apply_due(self, t: float) -> None:
        while self.next_event < len(self.events) and self.events[self.next_event][0] <= t:
            _, kind, value = self.events[self.next_event]
            if kind == "cooling":
                self.cooling_mean = value
            else:
                self.spring_force_n = max(self.spring_force_n + value, 0.0)
            self.next_event += 1

    def step(self, current_a: float, dt: float) -> dict[str, float]:
        """Advances by dt at current_a (finite, within range) and returns the true values."""
        self.current_a = current_a
        if dt > 0.0:
            n = max(math.ceil(dt / self.p["max_substep_s"]), 1)
            h = dt / n
            t0 = self.t
            for k in range(n):
                self._apply_due(t0 + k * h)
                self._substep(current_a, h)
            self.t = t0 + dt
        f = self.hyst.austenite
        temp = self.temperature_c
        sigma = self.stress(f, temp)[0]
        strain = self.strain(f, temp, sigma)
        return {
            "t": self.t,
            "strain_true": strain,
            "temperature_true_c": temp,
            "resistance_true_ohm": self.resistance(f, temp, strain),
            "xi": 1.0 - f,
            "stress_pa": sigma,
        }


# ---- mpc (2.37)-(2.40), with a minimal NPM (2.20)-(2.22) evaluator -------------------------
#
# Scalar code on Python floats (math.exp, like the core's libm), written to follow the core's
# operation order so that results agree to rounding. The NPM evaluator here is private to this
# section; its memory entries carry the derivatives d(T, y)/dU of extrema created inside a
# prediction ("dual numbers"), which is how the reference gets the exact Jacobian through a
# reversal: an independent formulation of what the core does with its anchor registry.

_MEMORY_CAPACITY = 32


def _logsig(n: float) -> float:
    if n >= 0.0:
        return 1.0 / (1.0 + math.exp(-n))
    e = math.exp(n)
    return e / (1.0 + e)


def _value(w: Sequence[float], t: float) -> float:
    s1 = _logsig(w[0] * t + w[2])
    s2 = _logsig(w[1] * t + w[3])
    return w[4] * s1 + w[5] * s2 + w[6]


def _slope(w: Sequence[float], t: float) -> float:
    s1 = _logsig(w[0] * t + w[2])
    s2 = _logsig(w[1] * t + w[3])
    return w[4] * w[0] * s1 * (1.0 - s1) + w[5] * w[1] * s2 * (1.0 - s2)


@dataclass(frozen=True)
class _Npm:
    """FOA (heating) and FOD (cooling) tables: levels and 7-weight rows, and the reversal eps."""

    foa_levels: list[float]
    foa_weights: list[list[float]]
    fod_levels: list[float]
    fod_weights: list[list[float]]
    eps: float = 0.0

    def table(self, branch: str) -> tuple[list[float], list[list[float]]]:
        if branch == "heating":
            return self.foa_levels, self.foa_weights
        return self.fod_levels, self.fod_weights

    @staticmethod
    def pair(levels: list[float], t_mem: float) -> tuple[int, float, int, float]:
        """(2.22): the two nearest curves and their weights; clamped outside the range."""
        last = len(levels) - 1
        if math.isnan(t_mem) or t_mem <= levels[0]:
            return 0, 1.0, min(1, last), 0.0
        if t_mem >= levels[last]:
            return last, 1.0, max(last - 1, 0), 0.0
        i = max(k for k in range(len(levels)) if levels[k] <= t_mem)
        t1, t2 = levels[i], levels[i + 1]
        return i, (t2 - t_mem) / (t2 - t1), i + 1, (t_mem - t1) / (t2 - t1)

    def active(self, m: _Mem) -> tuple[str, tuple[int, float, int, float], _Ext | None]:
        branch = m.branch()
        levels, _ = self.table(branch)
        if not m.stack:
            last = len(levels) - 1
            major = (0, 1.0, 1, 0.0) if branch == "heating" else (last, 1.0, last - 1, 0.0)
            return branch, major, None
        anchor = m.stack[-1]
        return branch, self.pair(levels, anchor.t), anchor

    def init(self, t0: float) -> _Mem:
        t0 = t0 if math.isfinite(t0) else self.foa_levels[0]
        return _Mem("heating", [], _Ext(t0, _value(self.foa_weights[0], t0)))

    def step(self, m: _Mem, t: float) -> tuple[float, float, bool]:
        """(2.20) with reversal and wiping-out; returns (y, dy/dT, peak_moved)."""
        if not math.isfinite(t):
            return math.nan, math.nan, False
        branch, reversed_ = m.reverse_and_wipe(t, self.eps, _MEMORY_CAPACITY)
        br, (i1, c1, i2, c2), anchor = self.active(m)
        _, weights = self.table(br)
        w1, w2 = weights[i1], weights[i2]
        y = c1 * _value(w1, t) + c2 * _value(w2, t)
        dy = c1 * _slope(w1, t) + c2 * _slope(w2, t)
        if anchor is not None:
            y = anchor.y + y - (c1 * _value(w1, anchor.t) + c2 * _value(w2, anchor.t))
        return y, dy, m.follow(t, y, branch, reversed_)

    def major_direction(self) -> float:
        """-1 if the strain falls along the major ascending curve, else +1 (core: same name)."""
        return -1.0 if self.major_span() > 0.0 else 1.0

    def major_span(self) -> float:
        """Strain at the lowest FOA level minus at the highest (core: `Npm::major_span`)."""
        lo, hi = self.foa_levels[0], self.foa_levels[-1]
        m = self.init(lo)
        y_lo = self.step(m, lo)[0]
        y_hi = self.step(m, hi)[0]
        return y_lo - y_hi


def _step_partials(th: Thermal, t: float, u: float, r: float, ts: float) -> tuple[float, ...]:
    """(2.38) and its partials, in the core's operation order."""
    a = math.pi * th.diameter_m * th.length_m
    c = th.mass_g * th.cp_j_per_g_k
    h = th.h0 + th.h2 * t * t
    dh = 2.0 * th.h2 * t
    nxt = t + ts * (th.power(u, r) - h * a * (t - th.ambient_c)) / c
    d_dt = 1.0 - ts * a * (h + dh * (t - th.ambient_c)) / c
    d_du = ts * th.dpower_du(u, r) / c
    return nxt, d_dt, d_du


def _steady_state(th: Thermal, u: float, r: float) -> float:
    a = math.pi * th.diameter_m * th.length_m
    p = th.power(u, r)
    t = th.ambient_c + p / (th.h0 * a)
    for _ in range(50):
        h = th.h0 + th.h2 * t * t
        f = p - h * a * (t - th.ambient_c)
        df = -a * (h + 2.0 * th.h2 * t * (t - th.ambient_c))
        nxt = t - f / df
        if not math.isfinite(nxt) or abs(nxt - t) < 1e-12:
            break
        t = nxt
    return t


def _steady_current(th: Thermal, t: float, r: float) -> float:
    h = th.h0 + th.h2 * t * t
    p = h * (math.pi * th.diameter_m * th.length_m) * (t - th.ambient_c)
    return th.input_for_power(p, r)


class MpcProblem(NamedTuple):
    """What one MPC solve is given, in the order of the core's `Mpc.solve`: the model, the
    thermal model and the settings, then T(k), the memory at k, u(k-1), R, the setpoints and
    the output bias (core: the `Mpc` with its model and an `MpcInput`)."""

    npm: _Npm
    th: Thermal
    s: dict[str, Any]
    t: float
    mem: _Mem
    u_prev: float
    r: float
    setpoints: Sequence[float]
    bias: float = 0.0


def mpc_residuals(p: MpcProblem, u: Sequence[float], t_target: float) -> tuple[Array, Array]:
    """Residuals e of (2.37) (normalised) and J = de/dU (rows x nu), prediction (2.38)/(2.39)."""
    npm, th, s, t, mem, u_prev, r, setpoints, bias = p
    nu, n1, n2, block = s["nu"], s["n1"], s["n2"], s["block"]
    m = mem.copy()
    dt = np.zeros(nu)
    res: list[float] = []
    rows: list[Array] = []
    direction = npm.major_direction() if s.get("monotone", False) else 0.0
    # The envelope starts at the present output, any first move continuing it (core:
    # `monotone_start`, the NaN direction).
    env: tuple[float, Array, float] | None = None
    if direction != 0.0:
        env = (npm.step(m.copy(), t)[0], np.zeros(nu), math.nan)
    span = npm.major_span() if th.latent_heat_j_per_g > 0.0 else 0.0
    y_prev = npm.step(m.copy(), t)[0] if span != 0.0 else math.nan
    for j in range(1, n2 + 1):
        i = min((j - 1) // block, nu - 1)
        t_before = t
        nxt, a, b = _step_partials(th, t, u[i], r, s["ts"])
        # Latent heat (core: same place): the step shrinks by f, constant in the Jacobian.
        f = 1.0
        if span != 0.0:
            f = th.latent_factor(nxt - t, npm.step(m.copy(), nxt)[0] - y_prev, span)
        t, a, b = t + (nxt - t) * f, 1.0 + (a - 1.0) * f, b * f
        moved_t = float(int(t > t_before) - int(t < t_before))
        dt = dt * a
        dt[i] += b
        y, slope, moved = npm.step(m, t)
        y_prev = y
        dy = dt * slope
        anchor = m.stack[-1] if m.stack else None
        if anchor is not None and anchor.dt is not None and anchor.dy is not None:
            # y = y_m + sum c_i(T_m) [f_i(T) - f_i(T_m)]: the anchor moves with U.
            br, (i1, c1, i2, c2), _ = npm.active(m)
            levels, weights = npm.table(br)
            w1, w2 = weights[i1], weights[i2]
            k = -(c1 * _slope(w1, anchor.t) + c2 * _slope(w2, anchor.t))
            if levels[0] < anchor.t < levels[-1] and i2 == i1 + 1:
                d1 = _value(w1, t) - _value(w1, anchor.t)
                d2 = _value(w2, t) - _value(w2, anchor.t)
                k += (d2 - d1) / (levels[i2] - levels[i1])
            dy = dy + (anchor.dy + anchor.dt * k)
        if moved:
            m.peak = _Ext(m.peak.t, m.peak.y, dt.copy(), dy.copy())
        # Monotone envelope (core: `monotone_envelope`): hold the last value where the model
        # moves against the wire's direction while the temperature keeps its own.
        continues = env is not None and (env[2] == moved_t or math.isnan(env[2]))
        if env is not None and direction != 0.0 and moved_t != 0.0 and continues:
            if (y - env[0]) * direction * moved_t < 0.0:
                y, dy = env[0], env[1]
        env = (y, dy, moved_t)
        if j >= n1:
            yd = setpoints[min(j, len(setpoints) - 1)]
            res.append((yd - (y + bias)) / s["y_scale"])
            rows.append(-dy / s["y_scale"])
    w = s["lambda"] / s["u_scale"]
    for i in range(nu):
        prev = u_prev if i == 0 else u[i - 1]
        row = np.zeros(nu)
        row[i] = w
        if i > 0:
            row[i - 1] = -w
        res.append(w * (u[i] - prev))
        rows.append(row)
    if s["terminal_weight"] > 0.0:
        res.append(s["terminal_weight"] * (t_target - t))
        rows.append(-s["terminal_weight"] * dt)
    return np.array(res), np.array(rows)


def mpc_feedforward(
    npm: _Npm,
    th: Thermal,
    s: dict[str, Any],
    mem: _Mem,
    r: float,
    t: float,
    y_target: float,
    hold_band: float = 0.0,
    t_hold: float = math.nan,
) -> tuple[float, float]:
    """T* nearest `t` where the NPM stepped straight from `mem` outputs y_target, on the side
    the wire has to go, or inside `hold_band` the last target `t_hold`, else `t`; and u_ff
    (core: `Mpc::feedforward`)."""

    def out(temp: float) -> float:
        return npm.step(mem.copy(), temp)[0] - y_target

    if not (math.isfinite(r) and r > 0.0):
        return math.nan, math.nan
    f_here = out(t)
    if not (math.isfinite(f_here) and math.isfinite(t)):
        return math.nan, math.nan
    f_hold = out(t_hold) if hold_band > 0.0 and math.isfinite(t_hold) else math.nan
    if abs(f_hold) <= hold_band:
        t_star = t_hold
    elif abs(f_here) <= hold_band:
        t_star = t
    else:
        cold = _steady_state(th, max(s["u_min"], 0.0), r)
        hot = _steady_state(th, s["u_max"], r)
        here = min(max(t, min(cold, hot)), max(cold, hot))
        heat = f_here * npm.major_direction() < 0.0
        f_start = f_here if here == t else out(here)
        found = _invert(out, here, f_start, hot if heat else cold)
        if found is None:
            return math.nan, math.nan
        t_star = found
    u_ff = min(max(_steady_current(th, t_star, r), s["u_min"]), s["u_max"])
    return t_star, u_ff


def _invert(
    out: Callable[[float], float], start: float, f_start: float, stop: float
) -> float | None:
    """Root of `out` nearest `start` (where it is `f_start`) toward `stop`: a scan of 24
    segments, then Illinois; `stop` without a sign change (core: `Mpc::invert`)."""
    a, fa = start, f_start
    for i in range(1, 25):
        if not math.isfinite(fa):
            return None
        if fa == 0.0:
            return a
        b = stop if i == 24 else start + (stop - start) * (i / 24)
        fb = out(b)
        if math.isfinite(fb) and (fb > 0.0) != (fa > 0.0):
            return _refine(out, a, fa, b, fb)
        a, fa = b, fb
    return stop if math.isfinite(fa) else None


def _refine(out: Callable[[float], float], a: float, fa: float, b: float, fb: float) -> float:
    """Illinois regula falsi on a bracket whose ends differ in sign (core: `Mpc::refine`)."""
    for _ in range(60):
        c = b - fb * (b - a) / (fb - fa)
        fc = out(c)
        if (fc > 0.0) != (fb > 0.0):
            a, fa = b, fb
        else:
            fa *= 0.5
        b, fb = c, fc
        if abs(fc) <= 1e-9 or abs(b - a) <= 1e-4:
            break
    return b


def _fault(s: dict[str, Any], status: str) -> dict[str, Any]:
    u = s["u_min"]
    return {"u": u, "u_vec": [u] * s["nu"], "cost": math.nan, "iterations": 0, "status": status}


def mpc_solve(p: MpcProblem, t_hold: float = math.nan) -> dict[str, Any]:
    """The LM MPC: (2.40) with the sign written out, box constraints by an active set."""
    npm, th, s, t, mem, u_prev, r, setpoints, bias = p
    nu, u_min, u_max = s["nu"], s["u_min"], s["u_max"]
    used = setpoints[: s["n2"] + 1]
    finite = all(math.isfinite(v) for v in (t, u_prev, r, bias, *used))
    if not (finite and r > 0.0 and len(setpoints) > 0):
        return _fault(s, "invalid_input")
    hold = min(max(u_prev, u_min), u_max)
    t_target = u_ff = math.nan
    if s["init"] != "hold" or s["terminal_weight"] > 0.0:
        y_target = setpoints[min(s["n2"], len(setpoints) - 1)] - bias
        held = all(v == setpoints[0] for v in used)
        band = s["hold_band"] if held else 0.0
        t_target, u_ff = mpc_feedforward(npm, th, s, mem, r, t, y_target, band, t_hold)
    t_term = t_target if math.isfinite(t_target) else t

    def evaluate(u: Array) -> tuple[float, Array, Array]:
        e, jac = mpc_residuals(p, u, t_term)
        return float(e @ e), jac.T @ jac, jac.T @ e

    if s["init"] == "hold":
        u = np.full(nu, hold)
    elif s["init"] == "feedforward":
        u = np.full(nu, u_ff if math.isfinite(u_ff) else hold)
    else:
        u, best = np.full(nu, hold), math.nan
        for c in (u_ff, hold, u_min, u_max):
            if math.isfinite(c):
                cost = evaluate(np.full(nu, c))[0]
                if math.isfinite(cost) and (math.isnan(best) or cost < best):
                    u, best = np.full(nu, c), cost
    cost, a_mat, g = evaluate(u)
    if not math.isfinite(cost):
        return _fault(s, "non_finite")
    mu, it, status, trace = s["mu0"], 0, "max_iterations", []
    if cost <= s["tol"]:
        status = "cost_tolerance"
    while status == "max_iterations" and it < s["max_iter"]:
        free = [
            not ((u[i] <= u_min and g[i] > 0) or (u[i] >= u_max and g[i] < 0)) for i in range(nu)
        ]
        if not any(f and g[i] != 0.0 for i, f in enumerate(free)):
            status = "stationary"
            break
        m = a_mat.copy()
        rhs = -g.copy()
        for i in range(nu):
            if free[i]:
                d = 1.0 if s["damping"] == "plain" else max(a_mat[i, i], 2.2250738585072014e-308)
                m[i, i] += mu * d
            else:
                m[i, :] = 0.0
                m[:, i] = 0.0
                m[i, i] = 1.0
                rhs[i] = 0.0
        it += 1
        step = np.linalg.solve(m, rhs)
        trial = np.clip(u + step, u_min, u_max)
        t_cost, t_a, t_g = evaluate(trial)
        accepted = t_cost < cost
        trace.append(
            {"iteration": it, "mu": mu, "cost": cost, "trial_cost": t_cost, "accepted": accepted}
        )
        if accepted:
            moved = float(np.max(np.abs(trial - u)))
            u, cost, a_mat, g = trial, t_cost, t_a, t_g
            mu = max(mu / s["mu_factor"], 1e-20)
            if cost <= s["tol"]:
                status = "cost_tolerance"
            elif moved <= s["tol_step"]:
                status = "step_tolerance"
        else:
            mu = min(mu * s["mu_factor"], 1e20)
    u = np.clip(u, u_min, u_max)
    return {
        "u": float(u[0]),
        "u_vec": [float(v) for v in u],
        "cost": cost,
        "iterations": it,
        "status": status,
        "t_target": t_target,
        "u_ff": u_ff,
        "trace": trace,
    }


# ---- correction: the trend output correction ------------------------------------------------


def kalata_gains(lam: float) -> tuple[float, float]:
    """Steady-state alpha-beta gains for the tracking index `lam` (Kalata 1984)."""
    lam = max(lam, 0.0)
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    return alpha, 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)


def trend_filter(
    y: Sequence[float],
    model_prior: Sequence[float],
    model_next: Sequence[float],
    accel: float = 1e-5,
    noise_samples: float = 1000.0,
    noise_var0: float = 1.6e-7,
    gate: float = 3.0,
    adapt_rate: float = 0.03,
    increment_gain: float = 0.0,
) -> tuple[Array, Array]:
    """The trend correction written out: `y_hat(k) = y_f + s + g clip(m_prior(k) - m(k-1))` at
    `gate (|s| + sigma)`, then `nu = y - y_hat`, the noise variance's running mean of
    `dd^2 / 6` (second differences of the measured strain), the process noise's log moved by
    `adapt_rate nu(k) nu(k-1) / E[nu^2]` (300-sample mean, within 1/100..100 x `accel`),
    Kalata's gains for `accel / sigma`, `y_f = y_hat + alpha nu`, `s += beta nu`. Non-finite
    samples are skipped; across them the prediction is `y_f + (m_prior(k) - m(last))`, and the
    first measurement after them restarts the filter there (rate 0, its noise kept)."""
    n = len(y)
    pred, var_out = np.full(n, np.nan), np.full(n, np.nan)
    level, rate, var, model = math.nan, 0.0, noise_var0, math.nan
    acc, nu_prev, nu_ms = accel, 0.0, 0.0
    missed = 0  # samples without a measurement since the last one (after a gap: restart)
    hist: list[float] = []  # the measured strains the filter has taken, last two kept

    def predict(mp: float) -> float:
        d = mp - model
        if missed > 0:
            return level + (d if math.isfinite(d) else 0.0)
        w = gate * (abs(rate) + math.sqrt(var))
        d = min(max(d, -w), w) if math.isfinite(d) else 0.0
        return level + rate + increment_gain * d

    for k in range(n):
        pred[k] = predict(model_prior[k])
        yk, mn = y[k], model_next[k]
        if not (math.isfinite(yk) and math.isfinite(mn)):
            missed += 1 if math.isfinite(level) else 0
        else:
            if not math.isfinite(level) or missed > 0:
                level, rate, nu_prev, model, missed = yk, 0.0, 0.0, mn, 0
                hist = [yk]
            else:
                yh = predict(model_prior[k])
                nu = yk - yh
                if len(hist) >= 2:
                    dd = yk - 2.0 * hist[-1] + hist[-2]
                    var = max(var + (dd * dd / 6.0 - var) / noise_samples, 2.2250738585072014e-308)
                ms = nu_ms + (nu * nu - nu_ms) / 300.0
                if ms > 0.0:
                    nu_ms = ms
                    step = adapt_rate * nu * nu_prev / ms
                    acc = min(max(math.exp(math.log(acc) + step), accel / 100.0), accel * 100.0)
                nu_prev = nu
                a, b = kalata_gains(acc / math.sqrt(var))
                level, rate, model = yh + a * nu, rate + b * nu, mn
                hist = [*hist[-1:], yk]
        var_out[k] = var
    return pred, var_out


# ---- pid ------------------------------------------------------------------------------------


def pid_from_step_response(
    gain: float, tau: float, dead_time: float, ts: float, u_min: float, u_max: float
) -> dict[str, float]:
    """IMC-PID for K exp(-theta s)/(tau s + 1), tau_c = theta_e = dead_time + ts/2."""
    theta = dead_time + 0.5 * ts
    tau_c = max(theta, ts)
    ti = tau + 0.5 * theta
    td = tau * theta / (2.0 * tau + theta)
    return {
        "kp": ti / (gain * (tau_c + 0.5 * theta)),
        "ti": ti,
        "td": td,
        "n_filter": 10.0,
        "tt": max(math.sqrt(ti * td), ts),
        "ts": ts,
        "u_min": u_min,
        "u_max": u_max,
    }


def fit_fopdt(ts: float, y: Sequence[float], du: float) -> tuple[float, float, float]:
    """Two-point (28.3 %, 63.2 %) first-order plus dead time fit: (gain, tau, dead_time)."""
    y = np.asarray(y, dtype=float)
    frac = (y - y[0]) / (y[-1] - y[0])

    def crossing(level: float) -> float:
        k = int(np.argmax(frac >= level))
        if k == 0:
            return 0.0
        return ts * ((k - 1) + (level - frac[k - 1]) / (frac[k] - frac[k - 1]))

    t28, t63 = crossing(0.283), crossing(0.632)
    tau = 1.5 * (t63 - t28)
    return float((y[-1] - y[0]) / du), tau, max(t63 - tau, 0.0)


@dataclass
class PidRef:
    """PID with back-calculation anti-windup and filtered derivative on the measurement."""

    s: dict[str, float]
    integral: float = 0.0
    derivative: float = 0.0
    y_prev: float | None = None

    def step(self, setpoint: float, y: float, ff: float = 0.0) -> float:
        s = self.s
        if not all(math.isfinite(v) for v in (setpoint, y, ff)):
            return s["u_min"]
        e = setpoint - y
        tf = s["td"] / s["n_filter"]
        if self.y_prev is None:
            self.derivative = 0.0
        else:
            self.derivative = (tf * self.derivative - s["kp"] * s["td"] * (y - self.y_prev)) / (
                tf + s["ts"]
            )
        v = s["kp"] * e + self.integral + self.derivative + ff
        u = min(max(v, s["u_min"]), s["u_max"])
        self.integral = (
            self.integral + s["kp"] * s["ts"] / s["ti"] * e + s["ts"] / s["tt"] * (u - v)
        )
        self.y_prev = y
        return u


# ---- sensing (3.4)-(3.6), (3.11) ---------------------------------------------------------


@dataclass(frozen=True)
class Bridge:
    """One half bridge and amplifier of (3.6); the thesis's G and GF, 5 V assumed."""

    excitation_v: float = 5.0
    r1_over_r2: float = 1.0
    amp_gain: float = 176.0
    gauge_factor: float = 3.56

    def volts_per_strain(self) -> float:
        """V_ex GF G / (1 + R1/R2)."""
        return self.excitation_v * self.gauge_factor * self.amp_gain / (1.0 + self.r1_over_r2)


def bridge_to_strain(b: Bridge, v_out: ArrayLike) -> Array:
    """(3.6) right: eps = V_out (1 + R1/R2) / (V_ex GF G)."""
    return (
        np.asarray(v_out, dtype=float)
        * (1.0 + b.r1_over_r2)
        / (b.excitation_v * b.gauge_factor * b.amp_gain)
    )


def strain_to_bridge(b: Bridge, strain: ArrayLike) -> Array:
    """(3.6) left: V_out = V_ex GF eps G / (1 + R1/R2)."""
    return (
        b.excitation_v
        * b.gauge_factor
        * np.asarray(strain, dtype=float)
        / (1.0 + b.r1_over_r2)
        * b.amp_gain
    )


def section_strain(force_n: ArrayLike, lever_m: ArrayLike, ei: float, r: float) -> Array:
    """(3.4): eps = -F y r / EI at the surface point facing the force."""
    return -np.asarray(force_n, dtype=float) * np.asarray(lever_m, dtype=float) * r / ei


def force_from_sections(eps1: ArrayLike, eps2: ArrayLike, ei: float, r: float, l_y: float) -> Array:
    """(3.5): F = (eps1 - eps2) EI / (r l_y)."""
    return (np.asarray(eps1, dtype=float) - np.asarray(eps2, dtype=float)) * ei / (r * l_y)


def tube_flexural_rigidity(e: float, outer_d: float, wall: float) -> float:
    """EI of a round tube: E pi (D^4 - d^4) / 64."""
    inner = outer_d - 2.0 * wall
    return float(e * np.pi * (outer_d**4 - inner**4) / 64.0)


def model_matrix(
    bridges: list[Bridge], ei: float, r: float, l_y: float, theta_x: float, theta_y: float
) -> Array:
    """T of (3.11) from (3.5), (3.6) and the sensor rotation: F = R^-T [F.n_x, F.n_y],
    n_x = (cos tx, sin tx), n_y = (-sin ty, cos ty); bridges [x1, x2, y1, y2]."""
    rt = np.array(
        [[np.cos(theta_x), np.sin(theta_x)], [-np.sin(theta_y), np.cos(theta_y)]], dtype=float
    )
    c = ei / (r * l_y)
    k = [b.volts_per_strain() for b in bridges]
    s = np.array([[c / k[0], -c / k[1], 0.0, 0.0], [0.0, 0.0, c / k[2], -c / k[3]]])
    return np.linalg.solve(rt, s)


def calibration_apply(t: ArrayLike, offsets: ArrayLike, volts: ArrayLike) -> Array:
    """(3.11): rows of [Fx, Fy] = T (V - offsets) for volts of shape (n, 4)."""
    v = np.atleast_2d(np.asarray(volts, dtype=float)) - np.asarray(offsets, dtype=float)
    return v @ np.asarray(t, dtype=float).T


def lowpass_filter(x: ArrayLike, cutoff_hz: float, dt: float, y0: float = 0.0) -> Array:
    """RC low-pass, exact for a held input: y(k+1) = a y(k) + (1 - a) x(k), a = exp(-dt/tau)."""
    a = np.exp(-dt * 2.0 * np.pi * cutoff_hz)
    y = y0
    out = np.empty(len(np.asarray(x)))
    for k, xk in enumerate(np.asarray(x, dtype=float)):
        y = a * y + (1.0 - a) * xk
        out[k] = y
    return out


def drift_warmup(tau_s: ArrayLike, gains_v: ArrayLike, t_on: ArrayLike) -> Array:
    """Drift (n, 4) after a cold switch-on: sum_j gains[:, j] (1 - exp(-t / tau_j))."""
    t = np.maximum(np.asarray(t_on, dtype=float), 0.0)[:, None]
    x = 1.0 - np.exp(-t / np.asarray(tau_s, dtype=float)[None, :])
    return x @ np.asarray(gains_v, dtype=float).T


def drift_simulate(
    tau_s: ArrayLike, gains_v: ArrayLike, dt: float, power: ArrayLike, x0: ArrayLike = (0, 0)
) -> tuple[Array, Array]:
    """Steps x_j <- a_j x_j + (1 - a_j) p with a_j = exp(-dt / tau_j); drift (n, 4), final x."""
    a = np.exp(-dt / np.asarray(tau_s, dtype=float))
    x = np.asarray(x0, dtype=float).copy()
    g = np.asarray(gains_v, dtype=float)
    out = []
    for p in np.asarray(power, dtype=float):
        x = a * x + (1.0 - a) * p
        out.append(g @ x)
    return np.array(out).reshape(-1, 4), x


def sensor_chain(
    bridges: list[Bridge],
    t: ArrayLike,
    offsets: ArrayLike,
    volts: ArrayLike,
    dt: float,
    power: float = 1.0,
    drift: tuple[ArrayLike, ArrayLike] | None = None,
    drift_at_offsets: ArrayLike = (0, 0),
    x0: ArrayLike = (0, 0),
) -> tuple[Array, Array]:
    """The per-sample chain: drift state stepped, dV = V - offsets - (d(x) - d(x_off)),
    strains by (3.6), forces T dV. Returns (forces (n, 2), strains (n, 4))."""
    v = np.atleast_2d(np.asarray(volts, dtype=float))
    n = v.shape[0]
    if drift is None:
        d = np.zeros((n, 4))
    else:
        tau, g = drift
        d, _ = drift_simulate(tau, g, dt, np.full(n, power), x0)
        d = d - np.asarray(g, dtype=float) @ np.asarray(drift_at_offsets, dtype=float)
    dv = v - np.asarray(offsets, dtype=float) - d
    strains = np.column_stack([bridge_to_strain(b, dv[:, j]) for j, b in enumerate(bridges)])
    return dv @ np.asarray(t, dtype=float).T, strains
