//! The classical Preisach table (the Everett function) and its evaluation.

use super::*;

/// The numerical Preisach model: validated levels and the triangular table of FOD samples.
///
/// Serialised as `{"levels": [...], "table": [[f00], [f10, f11], ...]}`; deserialising validates
/// exactly as [`ClassicalPreisach::new`] does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TableRepr", into = "TableRepr")]
pub struct ClassicalPreisach {
    levels: Vec<f64>,
    /// Row-major triangle: `f(L_i, L_j)` at `i (i + 1) / 2 + j`.
    samples: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TableRepr {
    levels: Vec<f64>,
    table: Vec<Vec<f64>>,
}

impl TryFrom<TableRepr> for ClassicalPreisach {
    type Error = Error;
    fn try_from(r: TableRepr) -> Result<Self, Error> {
        Self::new(r.levels, r.table)
    }
}

impl From<ClassicalPreisach> for TableRepr {
    fn from(m: ClassicalPreisach) -> Self {
        let table = m.table();
        TableRepr {
            levels: m.levels,
            table,
        }
    }
}

#[inline]
pub(super) fn tri(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

/// Checks that `levels` has at least two finite, strictly increasing values.
/// Largest magnitude of a level or a table sample: far beyond any temperature or strain, and
/// small enough that no difference of levels and no sum of the output's (at most `CAPACITY`)
/// table differences overflows, so finite inputs give a finite output (a table of 1.8e308 gave
/// `inf`: found by tests/fuzz_props.rs).
pub const MAX_MAGNITUDE: f64 = 1e300;

pub(super) fn validate_levels(levels: &[f64]) -> Result<(), Error> {
    if levels.len() < 2 {
        return Err(Error::InvalidInput(format!(
            "the classical Preisach model needs at least 2 levels, got {}",
            levels.len()
        )));
    }
    for (i, &l) in levels.iter().enumerate() {
        if !(l.is_finite() && l.abs() <= MAX_MAGNITUDE) {
            return Err(Error::InvalidInput(format!(
                "levels[{i}] = {l} is not finite with |level| <= {MAX_MAGNITUDE:e}"
            )));
        }
        if i > 0 && l <= levels[i - 1] {
            return Err(Error::InvalidInput(format!(
                "levels must be strictly increasing: levels[{i}] = {l} <= levels[{}] = {}",
                i - 1,
                levels[i - 1]
            )));
        }
    }
    Ok(())
}

impl ClassicalPreisach {
    /// Builds the model from `levels` (strictly increasing, finite, at least two) and `table`,
    /// where `table[i][j] = f(levels[i], levels[j])` for `j <= i` (row `i` has `i + 1` samples).
    /// Errors name the offending index and value.
    pub fn new(levels: Vec<f64>, table: Vec<Vec<f64>>) -> Result<Self, Error> {
        validate_levels(&levels)?;
        let n = levels.len();
        if table.len() != n {
            return Err(Error::InvalidInput(format!(
                "table has {} rows, expected one per level ({n})",
                table.len()
            )));
        }
        let mut samples = Vec::with_capacity(n * (n + 1) / 2);
        for (i, row) in table.iter().enumerate() {
            if row.len() != i + 1 {
                return Err(Error::InvalidInput(format!(
                    "table[{i}] has {} samples, expected {} (beta = levels[0..={i}])",
                    row.len(),
                    i + 1
                )));
            }
            for (j, &v) in row.iter().enumerate() {
                if !(v.is_finite() && v.abs() <= MAX_MAGNITUDE) {
                    return Err(Error::InvalidInput(format!(
                        "table[{i}][{j}] = {v} is not finite with |v| <= {MAX_MAGNITUDE:e}"
                    )));
                }
                samples.push(v);
            }
        }
        Ok(Self { levels, samples })
    }

    /// Builds the model from FOD sample curves; see [`resample_fods`].
    pub fn from_fods(levels: Vec<f64>, curves: &[Vec<(f64, f64)>]) -> Result<Self, Error> {
        let table = resample_fods(&levels, curves)?;
        Self::new(levels, table)
    }

    /// The levels `L_0 < ... < L_{N-1}`.
    pub fn levels(&self) -> &[f64] {
        &self.levels
    }

    /// The table as rows, `table[i][j] = f(L_i, L_j)`.
    pub fn table(&self) -> Vec<Vec<f64>> {
        (0..self.levels.len())
            .map(|i| self.samples[tri(i, 0)..=tri(i, i)].to_vec())
            .collect()
    }

    /// Lowest level `L_0` (`beta_0`).
    #[inline]
    pub fn low(&self) -> f64 {
        self.levels[0]
    }

    /// Highest level `L_{N-1}` (`alpha_0`).
    #[inline]
    pub fn high(&self) -> f64 {
        self.levels[self.levels.len() - 1]
    }

    #[inline]
    pub(super) fn sample(&self, i: usize, j: usize) -> f64 {
        self.samples[tri(i, j)]
    }

    /// Cell index `i` in `0..=N-2` with `L_i <= x <= L_{i+1}` and the fraction of `x` in it.
    #[inline]
    fn cell(&self, x: f64) -> (usize, f64) {
        let n = self.levels.len();
        let i = self
            .levels
            .partition_point(|&l| l <= x)
            .saturating_sub(1)
            .min(n - 2);
        let (l0, l1) = (self.levels[i], self.levels[i + 1]);
        (i, ((x - l0) / (l1 - l0)).clamp(0.0, 1.0))
    }

    /// `f(alpha, beta)` interpolated from the table (see the module docs); `beta` above `alpha`
    /// is taken as `alpha`, arguments outside the levels as the nearest level.
    #[inline]
    pub fn lookup(&self, alpha: f64, beta: f64) -> f64 {
        let beta = beta.min(alpha);
        let (i, s) = self.cell(alpha);
        let (j, r) = self.cell(beta);
        if j < i {
            let f00 = self.sample(i, j);
            let f01 = self.sample(i, j + 1);
            let f10 = self.sample(i + 1, j);
            let f11 = self.sample(i + 1, j + 1);
            (1.0 - s) * ((1.0 - r) * f00 + r * f01) + s * ((1.0 - r) * f10 + r * f11)
        } else {
            // Diagonal cell: linear on the triangle (i,i), (i+1,i), (i+1,i+1), in barycentric
            // weights so each vertex returns its sample exactly.
            let r = r.min(s);
            (1.0 - s) * self.sample(i, i)
                + (s - r) * self.sample(i + 1, i)
                + r * self.sample(i + 1, i + 1)
        }
    }

    /// The state on the major ascending branch at `t0`: all relays down at `L_0`, then the input
    /// raised monotonically to `t0` (clamped to the levels). NaN is an error.
    pub fn init_state(&self, t0: f64) -> Result<ClassicalState, Error> {
        if t0.is_nan() {
            return Err(Error::InvalidInput(
                "initial temperature t0 must not be NaN".into(),
            ));
        }
        Ok(ClassicalState {
            extrema: [0.0; CAPACITY],
            len: 0,
            input: t0.clamp(self.low(), self.high()),
            overflows: 0,
        })
    }

    /// Applies input `t` to the memory and returns the output (2.12)/(2.14). Allocation-free,
    /// `O(len log N)`. NaN returns NaN and leaves `state` unchanged; +-inf and other inputs
    /// outside the levels are clamped to them.
    pub fn step(&self, state: &mut ClassicalState, t: f64) -> f64 {
        if t.is_nan() {
            return f64::NAN;
        }
        let t = t.clamp(self.low(), self.high());
        if state.is_decreasing() {
            if t > state.input {
                state.push(state.input);
                self.wipe_up(state, t);
            } else {
                self.wipe_down(state, t);
            }
        } else if t < state.input {
            state.push(state.input);
            self.wipe_down(state, t);
        } else {
            self.wipe_up(state, t);
        }
        state.input = t;
        self.output(state)
    }

    /// Increasing input `t`: removes every (max, min) pair whose maximum `t` reaches.
    #[inline]
    fn wipe_up(&self, s: &mut ClassicalState, t: f64) {
        while s.len >= 2 && t >= s.extrema[s.len - 2] {
            s.len -= 2;
        }
    }

    /// Decreasing input `t`: removes every (max, previous min) pair whose minimum `t` reaches;
    /// reaching `L_0` empties the memory (all relays down).
    #[inline]
    fn wipe_down(&self, s: &mut ClassicalState, t: f64) {
        while s.len >= 1 {
            let beta_prev = if s.len >= 3 {
                s.extrema[s.len - 2]
            } else {
                self.low()
            };
            if t > beta_prev {
                break;
            }
            s.len = s.len.saturating_sub(2);
        }
    }

    /// The output (2.12) (decreasing) or (2.14) (increasing) of `state`, without changing it.
    pub fn output(&self, state: &ClassicalState) -> f64 {
        let e = state.extrema();
        let u = state.input;
        let mut y = self.sample(0, 0);
        let mut beta_prev = self.low();
        for pair in e.chunks_exact(2) {
            let (a, b) = (pair[0], pair[1]);
            y += self.lookup(a, b) - self.lookup(a, beta_prev);
            beta_prev = b;
        }
        if e.len() % 2 == 1 {
            let a = e[e.len() - 1];
            y += self.lookup(a, u) - self.lookup(a, beta_prev);
        } else {
            y += self.lookup(u, u) - self.lookup(u, beta_prev);
        }
        y
    }

    /// Checks that `state` is a valid memory for this model: input within the levels, and the
    /// staircase `L_0 < b_1 < b_2 < ... < a_2 < a_1 <= L_{N-1}` with the input between the last
    /// minimum and the last maximum. Used before restoring a snapshot.
    pub fn check_state(&self, state: &ClassicalState) -> Result<(), Error> {
        let (lo, hi) = (self.low(), self.high());
        let e = state.extrema();
        let u = state.input;
        if !(lo..=hi).contains(&u) {
            return Err(Error::InvalidInput(format!(
                "state.input = {u} is outside the levels [{lo}, {hi}]"
            )));
        }
        for (m, &x) in e.iter().enumerate() {
            let (a, b) = match m {
                0 => (lo, hi),
                1 => (lo, e[0]),
                _ => (e[m - 1].min(e[m - 2]), e[m - 1].max(e[m - 2])),
            };
            let ok = if m == 0 {
                x > a && x <= b
            } else {
                x > a && x < b
            };
            if !ok {
                return Err(Error::InvalidInput(format!(
                    "state.extrema[{m}] = {x} does not nest: it must lie between {a} and {b}"
                )));
            }
        }
        let n = e.len();
        if n > 0 {
            let prev = if n >= 2 { e[n - 2] } else { lo };
            let (a, b) = (e[n - 1].min(prev), e[n - 1].max(prev));
            if !(u > a && u < b) {
                return Err(Error::InvalidInput(format!(
                    "state.input = {u} must lie strictly between the last extrema {a} and {b}"
                )));
            }
        }
        Ok(())
    }
}
