//! The phase model: transformation windows and the Preisach hysteresis in the effective
//! temperature, with return-point memory and wiping-out.

use super::*;
use crate::Error;
use serde::{Deserialize, Serialize};

/// The four transformation temperatures (at the reference stress) of the hysteresis, in the
/// effective temperature `u`, C.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Windows {
    /// Austenite start A_s.
    pub as_c: f64,
    /// Austenite finish A_f.
    pub af_c: f64,
    /// Martensite start M_s.
    pub ms_c: f64,
    /// Martensite finish M_f.
    pub mf_c: f64,
}

impl Windows {
    /// The windows of a parameter set.
    pub fn of(p: &PlantParams) -> Self {
        Self {
            as_c: p.as_c,
            af_c: p.af_c,
            ms_c: p.ms_c,
            mf_c: p.mf_c,
        }
    }

    /// Major heating branch as an austenite fraction, and its slope: `F_A(u) = (1 - cos(pi (u -
    /// A_s) / (A_f - A_s))) / 2` inside the window (Liang-Rogers), 0 below, 1 above.
    #[inline]
    pub fn heating(&self, u: f64) -> (f64, f64) {
        if u <= self.as_c {
            (0.0, 0.0)
        } else if u >= self.af_c {
            (1.0, 0.0)
        } else {
            let w = self.af_c - self.as_c;
            let x = PI * (u - self.as_c) / w;
            (0.5 * (1.0 - x.cos()), 0.5 * PI / w * x.sin())
        }
    }

    /// Fraction of the cooling window not yet passed, and its slope: `G_M(u) = (1 + cos(pi (u -
    /// M_f) / (M_s - M_f))) / 2` inside the window, 1 below M_f, 0 above M_s. The major cooling
    /// branch's austenite fraction is `1 - G_M(u)`.
    #[inline]
    pub fn cooling(&self, u: f64) -> (f64, f64) {
        if u <= self.mf_c {
            (1.0, 0.0)
        } else if u >= self.ms_c {
            (0.0, 0.0)
        } else {
            let w = self.ms_c - self.mf_c;
            let x = PI * (u - self.mf_c) / w;
            (0.5 * (1.0 + x.cos()), -0.5 * PI / w * x.sin())
        }
    }
}

/// Value of the current branch at one input: austenite fraction, its slope, and how many
/// stored minor loops survive (the rest are wiped out at this input).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchPoint {
    /// Austenite fraction f = 1 - xi.
    pub austenite: f64,
    /// df/du along the branch.
    pub slope: f64,
    /// Number of stored (max, min) pairs that survive.
    pub level: usize,
}

/// Rate-independent phase hysteresis in the effective temperature `u`: a Preisach model whose
/// density factorises as `a(alpha) b(beta)` with `a` on the heating window and `b` on the
/// cooling window (the windows do not overlap), so that its Everett function is
/// `E(alpha, beta) = F_A(alpha) G_M(beta)` and the major loop is Liang-Rogers' cosine
/// kinetics.
///
/// The memory is the staircase of dominant extrema, stored already transformed:
/// `values = [a_1, g_1, a_2, g_2, ...]` with `a_k = F_A(max_k)` (strictly decreasing) and
/// `g_k = G_M(min_k)` (strictly decreasing), `g_0 = 1` implied (the wire starts martensitic).
/// An even length means the input is rising, odd falling. The austenite fraction is
/// `S_j + F_A(u) g_j` rising and `S_j + a_{j+1} (g_j - G_M(u))` falling, with
/// `S_j = sum_{k<=j} a_k (g_{k-1} - g_k)`; a pair is wiped out once `F_A(u) >= a_j` (rising)
/// or `G_M(u) >= g_j` (falling). Hence: return-point memory and wiping-out hold exactly, and
/// because the windows are disjoint a reversal leaves a flat dead band before the other
/// branch, so small excursions inside it change nothing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hysteresis {
    values: [f64; MEMORY_CAPACITY],
    len: usize,
    u: f64,
    austenite: f64,
    overflows: u64,
}

impl Hysteresis {
    /// A wire on the major heating branch from full martensite, at effective temperature `u`
    /// (austenite fraction `F_A(u)`, 0 below A_s).
    pub fn new(w: &Windows, u: f64) -> Self {
        Self {
            values: [0.0; MEMORY_CAPACITY],
            len: 0,
            u,
            austenite: w.heating(u).0,
            overflows: 0,
        }
    }

    /// Austenite fraction f.
    #[inline]
    pub fn austenite(&self) -> f64 {
        self.austenite
    }

    /// Martensite fraction xi = 1 - f.
    #[inline]
    pub fn martensite(&self) -> f64 {
        1.0 - self.austenite
    }

    /// The effective temperature of the last update, C.
    #[inline]
    pub fn input(&self) -> f64 {
        self.u
    }

    /// True when the memory is on a rising branch (it ends with a minimum, or is empty). In
    /// the saturated states the direction is immaterial: full martensite is kept rising, full
    /// austenite falling.
    #[inline]
    pub fn rising(&self) -> bool {
        self.len.is_multiple_of(2)
    }

    /// Number of stored extrema.
    #[inline]
    pub fn memory_len(&self) -> usize {
        self.len
    }

    /// Number of open minor loops (stored (maximum, minimum) pairs); 0 on a major branch.
    #[inline]
    pub fn loops(&self) -> usize {
        self.len / 2
    }

    /// How often the memory was full and its innermost loop had to be forgotten.
    #[inline]
    pub fn overflows(&self) -> u64 {
        self.overflows
    }

    #[inline]
    fn g(&self, j: usize) -> f64 {
        if j == 0 {
            1.0
        } else {
            self.values[2 * j - 1]
        }
    }

    /// `S_j`, summed in order k = 1..j (the NumPy reference sums the same way).
    #[inline]
    fn partial(&self, j: usize) -> f64 {
        let mut s = 0.0;
        for k in 1..=j {
            s += self.values[2 * k - 2] * (self.g(k - 1) - self.values[2 * k - 1]);
        }
        s
    }

    /// The current branch (rising or falling, as the memory says) evaluated at `u`, with the
    /// wiping-out of every loop that `u` passes; does not change the state.
    pub fn branch(&self, w: &Windows, u: f64) -> BranchPoint {
        if self.rising() {
            let (x, dx) = w.heating(u);
            let mut j = self.len / 2;
            while j > 0 && x >= self.values[2 * j - 2] {
                j -= 1;
            }
            let g = self.g(j);
            BranchPoint {
                austenite: self.partial(j) + x * g,
                slope: dx * g,
                level: j,
            }
        } else {
            let (y, dy) = w.cooling(u);
            let mut j = self.len / 2;
            while j > 0 && y >= self.values[2 * j - 1] {
                j -= 1;
            }
            let a = self.values[2 * j];
            BranchPoint {
                austenite: self.partial(j) + a * (self.g(j) - y),
                slope: -a * dy,
                level: j,
            }
        }
    }

    /// Records a reversal of the input at the current input `u`: a maximum (as `F_A(u)`) when
    /// it was rising, a minimum (as `G_M(u)`) when falling. The fraction does not change
    /// (`F_A(u) G_M(u) = 0` because the windows are disjoint). A reversal inside a saturated
    /// state (full martensite below A_s, full austenite above M_s) stores nothing, so the
    /// saturated states stay canonical: no memory, or the single maximum 1.
    fn reverse(&mut self, w: &Windows) {
        if self.rising() {
            let x = w.heating(self.u).0;
            if self.len == 0 && x == 0.0 {
                return;
            }
            self.make_room(w);
            self.values[self.len] = x;
        } else {
            let y = w.cooling(self.u).0;
            if self.len == 1 && self.values[0] == 1.0 && y == 0.0 {
                return;
            }
            self.make_room(w);
            self.values[self.len] = y;
        }
        self.len += 1;
    }

    /// Before a push into a full memory: forget the innermost complete loop (as if the input
    /// had wiped it out), and count it.
    fn make_room(&mut self, w: &Windows) {
        if self.len < MEMORY_CAPACITY {
            return;
        }
        self.overflows += 1;
        self.len -= 2;
        let j = self.len / 2;
        self.austenite = if self.rising() {
            self.partial(j) + w.heating(self.u).0 * self.g(j)
        } else {
            self.partial(j) + self.values[2 * j] * (self.g(j) - w.cooling(self.u).0)
        };
    }

    /// Makes `u` the current input with the fraction and surviving level found by `branch`.
    /// Saturation is stored canonically: full martensite as no memory at all, full austenite
    /// as the single maximum 1.
    pub(super) fn commit(&mut self, u: f64, point: BranchPoint) {
        self.len = if self.rising() {
            if point.level == 0 && point.austenite == 1.0 {
                self.values[0] = 1.0;
                1
            } else {
                2 * point.level
            }
        } else if point.level == 0 && point.austenite == 0.0 {
            0
        } else {
            2 * point.level + 1
        };
        self.u = u;
        self.austenite = point.austenite;
    }

    /// Registers a reversal if `u` moves against the current direction; returns whether it did.
    pub(super) fn orient(&mut self, w: &Windows, u: f64) -> bool {
        if (self.rising() && u < self.u) || (!self.rising() && u > self.u) {
            self.reverse(w);
            true
        } else {
            false
        }
    }

    /// Drives the hysteresis alone to effective temperature `u` (no heat, no spring): the
    /// rate-independent kinetics on their own. Returns the new austenite fraction.
    pub fn update(&mut self, w: &Windows, u: f64) -> f64 {
        if !u.is_finite() {
            return self.austenite;
        }
        self.orient(w, u);
        let point = self.branch(w, u);
        self.commit(u, point);
        self.austenite
    }

    pub(super) fn validate(&self) -> Result<(), Error> {
        if self.len > MEMORY_CAPACITY
            || !self.u.is_finite()
            || !(0.0..=1.0).contains(&self.austenite)
            || self.values[..self.len]
                .iter()
                .any(|v| !(0.0..=1.0).contains(v))
        {
            return Err(Error::Model(
                "plant snapshot: hysteresis memory out of range".into(),
            ));
        }
        Ok(())
    }
}
