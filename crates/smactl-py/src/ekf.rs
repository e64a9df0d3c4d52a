//! `Anpm`: the adaptive neural Preisach model (iterated EKF on the active curve pair, (2.23)-(2.33))
//! with its own hysteresis memory; `ekf_settings`: the named settings presets.

use crate::errors::{BindError, Result};
use crate::preisach::{branch_name, PyNpm};
use crate::settings;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use smactl_core::ekf::{Anpm, EkfReport, EkfSettings};
use smactl_core::preisach::{Branch, CurveTable, Memory, Npm};
use smactl_core::Error;

fn branch_from(name: &str) -> Result<Branch> {
    match name {
        "heating" | "foa" => Ok(Branch::Heating),
        "cooling" | "fod" => Ok(Branch::Cooling),
        _ => Err(BindError::from(Error::InvalidInput(format!(
            "branch must be 'heating' or 'cooling', got {name:?}"
        )))),
    }
}

fn settings_from(settings: Option<&Bound<'_, PyDict>>) -> Result<EkfSettings> {
    settings::over(
        EkfSettings::default(),
        settings,
        "ekf",
        settings::from_value("ekf"),
    )
}

/// A square matrix as a list of rows.
fn rows(n: usize, at: impl Fn(usize, usize) -> f64) -> Vec<Vec<f64>> {
    (0..n).map(|i| (0..n).map(|j| at(i, j)).collect()).collect()
}

fn table_dict<'py>(py: Python<'py>, npm: &Npm) -> Result<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let lists = |t: &CurveTable| -> Vec<Vec<f64>> {
        t.weights
            .iter()
            .map(|w| w.iter().copied().collect())
            .collect()
    };
    d.set_item("foa_levels", npm.foa.levels.clone())?;
    d.set_item("foa_weights", lists(&npm.foa))?;
    d.set_item("fod_levels", npm.fod.levels.clone())?;
    d.set_item("fod_weights", lists(&npm.fod))?;
    d.set_item("reversal_eps_c", npm.reversal_eps_c)?;
    Ok(d)
}

fn report_dict<'py>(py: Python<'py>, y_pred: f64, r: &EkfReport) -> Result<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("y_pred", y_pred)?;
    d.set_item("innovation", r.innovation)?;
    d.set_item("innovation_post", r.innovation_post)?;
    d.set_item("status", r.status.name())?;
    d.set_item("reason", r.status.reason())?;
    d.set_item("p_trace", r.p_trace)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("diverged", r.diverged)?;
    Ok(d)
}

/// The adaptive NPM (2.23)-(2.33) with its own memory of extrema.
#[pyclass(name = "Anpm", module = "smactl._core")]
pub struct PyAnpm {
    anpm: Anpm,
    mem: Memory,
}

#[pymethods]
impl PyAnpm {
    #[new]
    #[pyo3(signature = (foa_levels, foa_weights, fod_levels, fod_weights, settings=None,
                        reversal_eps_c=0.0, t0=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        foa_levels: Vec<f64>,
        foa_weights: Vec<Vec<f64>>,
        fod_levels: Vec<f64>,
        fod_weights: Vec<Vec<f64>>,
        settings: Option<&Bound<'_, PyDict>>,
        reversal_eps_c: f64,
        t0: Option<f64>,
    ) -> Result<Self> {
        // The model and its memory start as `Npm(...)` does; the EKF adapts that model.
        let PyNpm { npm, mem } = PyNpm::new(
            foa_levels,
            foa_weights,
            fod_levels,
            fod_weights,
            reversal_eps_c,
            t0,
        )?;
        let anpm = Anpm::new(npm, settings_from(settings)?)?;
        Ok(Self { anpm, mem })
    }

    /// Restarts the memory on the major loop at `t0`, heating (the adapted tables stay).
    fn reset(&mut self, t0: f64) {
        self.mem = self.anpm.npm().init(t0);
    }

    /// One sample: NPM step to `t`, EKF update with the measured strain `y_meas`.
    fn step<'py>(&mut self, py: Python<'py>, t: f64, y_meas: f64) -> Result<Bound<'py, PyDict>> {
        let (y, r) = self.anpm.step(&mut self.mem, t, y_meas);
        report_dict(py, y, &r)
    }

    /// `step` over two equal-length sequences, without the GIL; a dict of lists.
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        temps: Vec<f64>,
        ys: Vec<f64>,
    ) -> Result<Bound<'py, PyDict>> {
        if temps.len() != ys.len() {
            return Err(BindError::from(Error::InvalidInput(format!(
                "temps and ys must have the same length, got {} and {}",
                temps.len(),
                ys.len()
            ))));
        }
        let (anpm, mem) = (&mut self.anpm, &mut self.mem);
        let out: Vec<(f64, EkfReport)> = py.detach(move || {
            temps
                .iter()
                .zip(ys.iter())
                .map(|(t, y)| anpm.step(mem, *t, *y))
                .collect()
        });
        let d = PyDict::new(py);
        d.set_item("y_pred", out.iter().map(|o| o.0).collect::<Vec<_>>())?;
        d.set_item(
            "innovation",
            out.iter().map(|o| o.1.innovation).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "innovation_post",
            out.iter().map(|o| o.1.innovation_post).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "status",
            out.iter().map(|o| o.1.status.name()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "reason",
            out.iter().map(|o| o.1.status.reason()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "p_trace",
            out.iter().map(|o| o.1.p_trace).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "iterations",
            out.iter().map(|o| o.1.iterations).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "diverged",
            out.iter().map(|o| o.1.diverged).collect::<Vec<_>>(),
        )?;
        Ok(d)
    }

    /// The adapted model's strain at `t` from the current memory; changes nothing.
    fn predict(&self, t: f64) -> f64 {
        self.anpm.predict(&self.mem, t)
    }

    /// The adapted tables: `foa_levels`, `foa_weights`, `fod_levels`, `fod_weights`,
    /// `reversal_eps_c`.
    fn tables<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        table_dict(py, self.anpm.npm())
    }

    /// The offline tables the adaptation started from.
    fn offline_tables<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        table_dict(py, self.anpm.offline())
    }

    /// The 14 x 14 covariance of the active pair (zeros before the first update).
    fn covariance(&self) -> Vec<Vec<f64>> {
        let p = self.anpm.p();
        rows(p.nrows(), |i, j| p[(i, j)])
    }

    /// The 7 x 7 covariance of curve `i` of a table ('heating'/'foa' or 'cooling'/'fod').
    fn curve_covariance(&self, branch: &str, i: usize) -> Result<Vec<Vec<f64>>> {
        let b = branch_from(branch)?;
        let c = self.anpm.curve_cov(b, i).ok_or_else(|| {
            BindError::from(Error::InvalidInput(format!(
                "curve {i} is out of range for the {branch} table"
            )))
        })?;
        Ok(rows(c.nrows(), |i, j| c[(i, j)]))
    }

    /// `(branch, i1, i2)` of the pair the covariance describes, or None.
    fn active_pair(&self) -> Option<(&'static str, usize, usize)> {
        self.anpm.key().map(|k| (branch_name(k.branch), k.i1, k.i2))
    }

    /// The settings as a dict.
    fn settings<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyAny>> {
        settings::to_py(py, self.anpm.settings())
    }

    /// Counters: updated, skipped, rejected, consecutive_rejected, resets, diverged.
    fn health<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        let h = self.anpm.health();
        let d = PyDict::new(py);
        d.set_item("updated", h.updated)?;
        d.set_item("skipped", h.skipped)?;
        d.set_item("rejected", h.rejected)?;
        d.set_item("consecutive_rejected", h.consecutive_rejected)?;
        d.set_item("resets", h.resets)?;
        d.set_item("diverged", h.diverged)?;
        Ok(d)
    }

    /// True once divergence was detected (until `reset_to_offline`).
    #[getter]
    fn diverged(&self) -> bool {
        self.anpm.diverged()
    }

    /// The extrema in memory, oldest first, as `(t, y)` pairs, and the current branch.
    fn memory(&self) -> (Vec<(f64, f64)>, &'static str) {
        (
            self.mem.extrema().iter().map(|e| (e.t, e.y)).collect(),
            branch_name(self.mem.branch()),
        )
    }

    /// Restores the offline tables and covariances (the fallback of a diverged model).
    fn reset_to_offline(&mut self) {
        self.anpm.reset_to_offline();
    }

    /// The whole state (filter and memory) as JSON; `restore` brings it back bit for bit.
    fn snapshot(&self) -> Result<String> {
        // A tuple serialises as the JSON array [anpm, memory].
        serde_json::to_string(&(&self.anpm, &self.mem))
            .map_err(|e| BindError::from(Error::Model(format!("ekf snapshot: {e}"))))
    }

    /// Replaces the state with a snapshot; a malformed or inconsistent one changes nothing.
    fn restore(&mut self, text: &str) -> Result<()> {
        let (anpm, mem): (Anpm, Memory) = serde_json::from_str(text)
            .map_err(|e| BindError::from(Error::Model(format!("ekf snapshot: {e}"))))?;
        self.anpm = anpm;
        self.mem = mem;
        Ok(())
    }

    fn __repr__(&self) -> String {
        let h = self.anpm.health();
        format!(
            "Anpm(updated={}, rejected={}, skipped={}, diverged={})",
            h.updated, h.rejected, h.skipped, h.diverged
        )
    }
}

/// The settings of a named preset as a dict: 'default' (measured for prediction in SI units)
/// or 'thesis' ((2.36): Q = 0.1 I, R = 0.05, n = 2).
#[pyfunction]
#[pyo3(signature = (preset="default"))]
fn ekf_settings<'py>(py: Python<'py>, preset: &str) -> Result<Bound<'py, PyAny>> {
    let s = match preset {
        "default" => EkfSettings::default(),
        "thesis" => EkfSettings::thesis(),
        _ => {
            return Err(BindError::from(Error::InvalidInput(format!(
                "ekf preset must be 'default' or 'thesis', got {preset:?}"
            ))))
        }
    };
    settings::to_py(py, &s)
}

pub fn register(m: &Bound<'_, PyModule>) -> Result<()> {
    m.add_class::<PyAnpm>()?;
    m.add_function(wrap_pyfunction!(ekf_settings, m)?)?;
    Ok(())
}
