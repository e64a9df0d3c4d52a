"""The identification experiment's schedule (SPEC section 4, thesis section 2.7.1): its settings
(`IdentifySettings`) and the currents it commands, phase by phase (`protocol`).

**The protocol.** `levels + 1` currents evenly spaced from `i_min` to `i_max`; FOD curves reverse
at the upper `levels` of them (the last at `i_max`: the major descending curve), FOA curves at
the lower `levels` (the first at `i_min`: the major ascending curve). No curve reverses at its
own resting current, so none is degenerate. Every current change is a ramp at `rate_a_per_s`.

- Lead-in: `i_min` held for `settle_s` (the wire cools into martensite, on the major ascending
  curve).
- FOD_k: ramp `i_min -> I_k` (along the major ascending curve), optionally hold `I_k` for
  `dwell_s`, ramp back to `i_min`, hold `i_min` for `settle_s`.
- Transition: ramp `i_min -> i_max`, hold `i_max` for `settle_s` (full austenite, on the major
  descending curve).
- FOA_k: ramp `i_max -> I_k`, optional dwell, ramp back to `i_max`, hold `settle_s`.
- Check (`check_step_s` > 0): from the hot rest, ramps at 20 mA/s between the levels
  `CHECK_STEPS` of the range, each held `check_step_s`, back to `i_max`: the data the latent
  heat is chosen on (`fitting`).
- End: ramp down to `i_min`, then zero current.

**Why no dwell by default.** Holding the reversal current looks cleaner but is worse (measured
on every simulated preset, docs/identification.md): the wire keeps transforming during the hold
(latent heat slows its temperature) while the estimate, which has no latent heat, settles and
even falls (the resistance drops as the wire contracts), so every curve starts off the major
curve it left, inconsistently with the ramp-rate reversals of operation. `dwell_s` is kept as
an option.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from smactl.config.schema import HARD_MAX_CURRENT_A
from smactl.model.identify.errors import IdentifyError

#: Highest current identification may command (the config's hard limit).
MAX_CURRENT_A = HARD_MAX_CURRENT_A
#: Phases of the schedule, in the order a curve runs them.
PHASES = ("settle", "approach", "dwell", "reverse", "tail", "end")

#: The thesis's protocol currents (section 2.7.1), A, on its wire (Table 2.1).
THESIS_RANGE_A = (0.15, 0.5)


@dataclass(frozen=True)
class IdentifySettings:
    """The identification protocol (see the module doc). Defaults are the thesis's: 13 FOD and
    13 FOA curves between 150 and 500 mA at 5 mA/s, Ts = 30 ms."""

    #: Lowest current, A (the FOD curves' rest, the FOA curves' lowest reversal).
    i_min_a: float = THESIS_RANGE_A[0]
    #: Highest current, A (the FOA curves' rest, the FOD curves' highest reversal).
    i_max_a: float = THESIS_RANGE_A[1]
    #: Curves per family.
    levels: int = 13
    #: Ramp rate, A/s.
    rate_a_per_s: float = 0.005
    #: Hold at each reversal current, s (0: reverse at once, as in operation; see the module doc).
    dwell_s: float = 0.0
    #: Hold at the rest current after each curve (and before the first of a family), s.
    settle_s: float = 30.0
    #: Sample period, s.
    ts: float = 0.03
    #: Deterministic LM starts per curve (`smactl._core.train_curve`).
    starts: int = 8
    #: Hold of each current step of the latent-heat check, s (0: no check; the latent heat is
    #: then the thermal model's as given). See `CHECK_STEPS` and `fit`.
    check_step_s: float = 15.0

    def validate(self) -> None:
        """Raises IdentifyError naming the first bad setting and its value."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise IdentifyError(f"identify.{f.name} = {v!r}: must be a finite number")
        for name in ("levels", "starts"):
            if not float(getattr(self, name)).is_integer():
                raise IdentifyError(
                    f"identify.{name} = {getattr(self, name)!r}: must be an integer"
                )
        checks = [
            ("i_min_a", 0.0 <= self.i_min_a < MAX_CURRENT_A, f"in [0, {MAX_CURRENT_A}) A"),
            (
                "i_max_a",
                self.i_min_a < self.i_max_a <= MAX_CURRENT_A,
                f"greater than i_min_a ({self.i_min_a}) and <= {MAX_CURRENT_A} A",
            ),
            ("levels", 2 <= self.levels <= 64, "between 2 and 64"),
            ("rate_a_per_s", 1e-4 <= self.rate_a_per_s <= 1.0, "in [1e-4, 1] A/s"),
            ("dwell_s", 0.0 <= self.dwell_s <= 600.0, "in [0, 600] s"),
            ("settle_s", 0.0 <= self.settle_s <= 600.0, "in [0, 600] s"),
            ("ts", 1e-3 <= self.ts <= 1.0, "in [0.001, 1] s"),
            ("starts", 1 <= self.starts <= 1000, "between 1 and 1000"),
            ("check_step_s", 0.0 <= self.check_step_s <= 600.0, "in [0, 600] s"),
        ]
        for name, ok, why in checks:
            if not ok:
                raise IdentifyError(f"identify.{name} = {getattr(self, name)!r}: must be {why}")
        step = (self.i_max_a - self.i_min_a) / self.levels
        if step / self.rate_a_per_s < 4 * self.ts:
            raise IdentifyError(
                f"identify.rate_a_per_s = {self.rate_a_per_s!r}: too fast for the level spacing "
                f"({step * 1e3:.3g} mA) at ts = {self.ts} s; a ramp between levels needs at "
                "least 4 samples"
            )

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> IdentifySettings:
        """From a plain mapping (a JSON attachment, a config table); unknown keys are errors."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(m) - known)
        if unknown:
            raise IdentifyError(
                f"identify: unknown setting(s) {unknown}, expected some of {sorted(known)}"
            )
        # Logs written before the latent-heat check had none.
        kw: dict[str, Any] = {"check_step_s": 0.0}
        for f in fields(cls):
            if f.name in m:
                v = m[f.name]
                if f.type in ("int", int) and isinstance(v, float) and v.is_integer():
                    v = int(v)
                kw[f.name] = v
        s = cls(**kw)
        s.validate()
        return s

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able settings."""
        return asdict(self)

    def level_currents(self, kind: str) -> np.ndarray:
        """The reversal currents of one family: of `levels + 1` currents evenly spaced from
        `i_min` to `i_max`, FOD takes the upper `levels` (the last is `i_max`), FOA the lower
        (the first is `i_min`)."""
        grid = np.linspace(self.i_min_a, self.i_max_a, self.levels + 1)
        return grid[1:] if kind == "fod" else grid[:-1]

    def duration_s(self) -> float:
        """Total protocol time, s."""
        return sum(len(b.currents) for b in protocol(self)) * self.ts


@dataclass(frozen=True)
class Block:
    """One phase of the schedule: the current commanded in each of its periods."""

    curve: str | None  # "fod" | "foa" | None (lead-in, transition, end)
    index: int
    level_a: float
    phase: str
    currents: np.ndarray


def _ramp(a: float, b: float, rate: float, ts: float) -> np.ndarray:
    """The currents of a ramp from `a` (excluded) to `b` (included) at `rate`."""
    n = max(1, math.ceil(abs(b - a) / (rate * ts) - 1e-9))
    return a + (b - a) * np.arange(1, n + 1) / n


def _hold(value: float, seconds: float, ts: float) -> np.ndarray:
    return np.full(max(1, round(seconds / ts)), float(value))


def protocol(s: IdentifySettings) -> list[Block]:
    """The whole schedule, block by block (see the module doc)."""
    s.validate()
    out = [Block(None, -1, math.nan, "settle", _hold(s.i_min_a, s.settle_s, s.ts))]
    for kind, rest in (("fod", s.i_min_a), ("foa", s.i_max_a)):
        if kind == "foa":
            out.append(
                Block(None, -1, math.nan, "approach", _ramp(s.i_min_a, rest, s.rate_a_per_s, s.ts))
            )
            out.append(Block(None, -1, math.nan, "settle", _hold(rest, s.settle_s, s.ts)))
        for i, level in enumerate(s.level_currents(kind)):
            lv = float(level)
            out.append(Block(kind, i, lv, "approach", _ramp(rest, lv, s.rate_a_per_s, s.ts)))
            if s.dwell_s > 0:
                out.append(Block(kind, i, lv, "dwell", _hold(lv, s.dwell_s, s.ts)))
            out += [
                Block(kind, i, lv, "reverse", _ramp(lv, rest, s.rate_a_per_s, s.ts)),
                Block(kind, i, lv, "tail", _hold(rest, s.settle_s, s.ts)),
            ]
    if s.check_step_s > 0:
        span = s.i_max_a - s.i_min_a
        prev, parts = s.i_max_a, []
        for f in CHECK_STEPS:
            level = s.i_min_a + f * span
            parts += [
                _ramp(prev, level, CHECK_RATE_A_PER_S, s.ts),
                _hold(level, s.check_step_s, s.ts),
            ]
            prev = level
        out.append(Block(None, -1, math.nan, "check", np.concatenate(parts)))
    end = np.concatenate([_ramp(s.i_max_a, s.i_min_a, s.rate_a_per_s, s.ts), [0.0]])
    out.append(Block(None, -1, math.nan, "end", end))
    return out


#: The latent-heat check's current steps, as fractions of `i_min .. i_max`: from the hot rest
#: at `i_max` (the FOA family's last tail) across the whole range and parts of it, both ways,
#: ending at `i_max` where the end ramp starts. Steps are where the latent heat shows: the
#: ramps are slow enough to hide it (docs/identification.md).
CHECK_STEPS = (0.0, 0.57, 1.0, 0.29, 0.0, 0.86, 0.43, 1.0)
#: Ramp rate between the check's levels, A/s: the fastest of the thesis's validation rates.
CHECK_RATE_A_PER_S = 0.02
