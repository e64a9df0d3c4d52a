//! `Npm`: the neural Preisach model with its own hysteresis memory.

use crate::errors::{BindError, Result};
use crate::mlp::weights_from;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use smactl_core::preisach::{Branch, CurveTable, Memory, Npm};
use smactl_core::Error;

/// Builds a validated table from Python lists.
pub fn table_from(name: &str, levels: Vec<f64>, weights: Vec<Vec<f64>>) -> Result<CurveTable> {
    let w = weights
        .into_iter()
        .map(weights_from)
        .collect::<Result<Vec<_>>>()?;
    Ok(CurveTable::new(name, levels, w)?)
}

/// Builds a validated model from the four table lists.
pub fn npm_from(
    foa_levels: Vec<f64>,
    foa_weights: Vec<Vec<f64>>,
    fod_levels: Vec<f64>,
    fod_weights: Vec<Vec<f64>>,
    reversal_eps_c: f64,
) -> Result<Npm> {
    let foa = table_from("foa", foa_levels, foa_weights)?;
    let fod = table_from("fod", fod_levels, fod_weights)?;
    Ok(Npm::new(foa, fod, reversal_eps_c)?)
}

fn table_lists(t: &CurveTable) -> (Vec<f64>, Vec<Vec<f64>>) {
    (
        t.levels.clone(),
        t.weights
            .iter()
            .map(|w| w.iter().copied().collect())
            .collect(),
    )
}

/// Name of a branch as Python sees it.
pub fn branch_name(b: Branch) -> &'static str {
    match b {
        Branch::Heating => "heating",
        Branch::Cooling => "cooling",
    }
}

/// The neural Preisach model (2.20)-(2.22) and its memory of extrema.
#[pyclass(name = "Npm", module = "smactl._core")]
pub struct PyNpm {
    pub npm: Npm,
    pub mem: Memory,
}

#[pymethods]
impl PyNpm {
    #[new]
    #[pyo3(signature = (foa_levels, foa_weights, fod_levels, fod_weights, reversal_eps_c=0.0, t0=None))]
    pub(crate) fn new(
        foa_levels: Vec<f64>,
        foa_weights: Vec<Vec<f64>>,
        fod_levels: Vec<f64>,
        fod_weights: Vec<Vec<f64>>,
        reversal_eps_c: f64,
        t0: Option<f64>,
    ) -> Result<Self> {
        let npm = npm_from(
            foa_levels,
            foa_weights,
            fod_levels,
            fod_weights,
            reversal_eps_c,
        )?;
        let mem = npm.init(t0.unwrap_or(npm.foa.levels[0]));
        Ok(Self { npm, mem })
    }

    /// Restarts the memory on the major loop at temperature `t0`.
    fn reset(&mut self, t0: f64) {
        self.mem = self.npm.init(t0);
    }

    /// Advances to temperature `t` and returns the strain (nan for a non-finite `t`, memory kept).
    fn step(&mut self, t: f64) -> f64 {
        self.npm.step(&mut self.mem, t)
    }

    /// Runs a sequence of temperatures and returns the strains; the GIL is released.
    fn run(&mut self, py: Python<'_>, temps: Vec<f64>) -> Vec<f64> {
        let mut out = vec![0.0; temps.len()];
        let (npm, mem) = (&self.npm, &mut self.mem);
        py.detach(|| npm.run(mem, &temps, &mut out));
        out
    }

    /// The active branch's output at `t`, without advancing the memory.
    fn output(&self, t: f64) -> f64 {
        self.npm.output(&self.npm.active(&self.mem), t)
    }

    /// The active branch: `{"branch", "i1", "c1", "i2", "c2", "anchor": (t, y) | None}`.
    fn active<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        let a = self.npm.active(&self.mem);
        let d = PyDict::new(py);
        d.set_item("branch", branch_name(a.branch))?;
        d.set_item("i1", a.pair.i1)?;
        d.set_item("c1", a.pair.c1)?;
        d.set_item("i2", a.pair.i2)?;
        d.set_item("c2", a.pair.c2)?;
        d.set_item("anchor", a.anchor.map(|e| (e.t, e.y)))?;
        Ok(d)
    }

    /// The stored extrema `(t, y)`, oldest first.
    fn memory(&self) -> Vec<(f64, f64)> {
        self.mem.extrema().iter().map(|e| (e.t, e.y)).collect()
    }

    /// Times a full memory dropped its innermost loop.
    #[getter]
    fn overflows(&self) -> u64 {
        self.mem.overflows()
    }

    /// `{"foa": (levels, weights), "fod": (levels, weights), "reversal_eps_c": float}`.
    fn tables<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("foa", table_lists(&self.npm.foa))?;
        d.set_item("fod", table_lists(&self.npm.fod))?;
        d.set_item("reversal_eps_c", self.npm.reversal_eps_c)?;
        Ok(d)
    }

    /// The memory as JSON; `restore` of it continues bit for bit.
    fn snapshot(&self) -> String {
        serde_json::to_string(&self.mem).unwrap_or_default()
    }

    /// Restores a memory written by `snapshot`.
    fn restore(&mut self, text: &str) -> Result<()> {
        self.mem = serde_json::from_str(text)
            .map_err(|e| BindError::from(Error::Model(format!("NPM memory snapshot: {e}"))))?;
        Ok(())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> Result<()> {
    m.add("MEMORY_CAPACITY", smactl_core::preisach::MEMORY_CAPACITY)?;
    m.add_class::<PyNpm>()?;
    Ok(())
}
