//! `Plant`: the simulated SMA wire of SPEC section 3 (smactl_core::plant), wrappers only.

use crate::errors::{BindError, Result};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use smactl_core::plant::{
    Disturbance, Family, Plant, PlantParams, PlantSample, MAX_STEP_S, PRESETS, TUBE_REMOVED_FACTOR,
    TUBE_REMOVED_FLUCTUATION,
};
use smactl_core::Error;

/// Parameters of `preset` with the entries of `overrides` replacing single fields; unknown
/// names and non-numbers are errors, and the result is validated.
fn params_from(preset: &str, overrides: Option<&Bound<'_, PyDict>>) -> Result<PlantParams> {
    let base = PlantParams::preset(preset)?;
    let Some(overrides) = overrides else {
        return Ok(base);
    };
    let mut value = serde_json::to_value(base)
        .map_err(|e| BindError::from(Error::InvalidInput(format!("plant parameters: {e}"))))?;
    let Some(fields) = value.as_object_mut() else {
        return Err(BindError::from(Error::InvalidInput(
            "plant parameters: not an object".into(),
        )));
    };
    for (k, v) in overrides.iter() {
        let key: String = k.extract().map_err(|_| {
            BindError::from(Error::InvalidInput(
                "plant parameter names must be strings".into(),
            ))
        })?;
        if !fields.contains_key(&key) {
            let mut names: Vec<&String> = fields.keys().collect();
            names.sort();
            let names: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
            return Err(BindError::from(Error::InvalidInput(format!(
                "unknown plant parameter '{key}', expected one of: {}",
                names.join(", ")
            ))));
        }
        let x: f64 = v.extract().map_err(|_| {
            BindError::from(Error::InvalidInput(format!(
                "plant.{key} must be a number, got {}",
                v.repr().map(|r| r.to_string()).unwrap_or_default()
            )))
        })?;
        if !x.is_finite() {
            return Err(BindError::from(Error::InvalidInput(format!(
                "plant.{key} must be finite, got {x}"
            ))));
        }
        fields.insert(key, serde_json::Value::from(x));
    }
    let p: PlantParams = serde_json::from_value(value)
        .map_err(|e| BindError::from(Error::InvalidInput(format!("plant parameters: {e}"))))?;
    p.validate()?;
    Ok(p)
}

fn params_dict<'py>(py: Python<'py>, p: &PlantParams) -> Result<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    if let serde_json::Value::Object(fields) = serde_json::to_value(p)
        .map_err(|e| BindError::from(Error::InvalidInput(format!("plant parameters: {e}"))))?
    {
        for (k, v) in fields {
            d.set_item(k, v.as_f64().unwrap_or(f64::NAN))?;
        }
    }
    Ok(d)
}

fn sample_dict<'py>(py: Python<'py>, s: &PlantSample) -> Result<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", s.t)?;
    d.set_item("strain", s.strain)?;
    d.set_item("strain_true", s.strain_true)?;
    d.set_item("temperature_true_c", s.temperature_true_c)?;
    d.set_item("current_a", s.current_a)?;
    d.set_item("current_true_a", s.current_true_a)?;
    d.set_item("voltage_v", s.voltage_v)?;
    d.set_item("resistance_true_ohm", s.resistance_true_ohm)?;
    d.set_item("xi", s.xi)?;
    d.set_item("stress_pa", s.stress_pa)?;
    d.set_item("cooling_factor", s.cooling_factor)?;
    d.set_item("input_fault", s.input_fault)?;
    Ok(d)
}

/// The simulated SMA wire: a physically based plant that is not the controller's model
/// (heat with latent heat, bias spring, phase- and temperature-dependent resistance, noisy
/// quantised measurements, scripted cooling and load disturbances), of one of two families
/// chosen by the preset: Preisach/Liang-Rogers phase kinetics with return-point memory
/// (`flexinol_*`), or a wire of many grains with their own transformation temperatures,
/// Clausius-Clapeyron slopes and rate limits (`grains_*`). Deterministic given its seed.
#[pyclass(name = "Plant", module = "smactl._core")]
pub struct PyPlant {
    inner: Plant,
}

#[pymethods]
impl PyPlant {
    /// A plant from `preset` (see `presets()`), with `params` overriding single fields.
    #[new]
    #[pyo3(signature = (params=None, seed=0, preset="flexinol_90c"))]
    fn new(params: Option<&Bound<'_, PyDict>>, seed: u64, preset: &str) -> Result<Self> {
        let p = params_from(preset, params)?;
        Ok(Self {
            inner: Plant::new(p, seed)?,
        })
    }

    /// Mean convection multiplier with the shielding tube removed.
    #[classattr]
    const TUBE_REMOVED_FACTOR: f64 = TUBE_REMOVED_FACTOR;

    /// Relative RMS of the cooling-rate fluctuation with the tube removed.
    #[classattr]
    const TUBE_REMOVED_FLUCTUATION: f64 = TUBE_REMOVED_FLUCTUATION;

    /// Longest `dt` one `step` integrates (longer is clamped and flagged), s.
    #[classattr]
    const MAX_STEP_S: f64 = MAX_STEP_S;

    /// Names of the parameter presets; with `family` ("preisach" or "grains") only that
    /// family's.
    #[staticmethod]
    #[pyo3(signature = (family=None))]
    fn presets(family: Option<&str>) -> Result<Vec<&'static str>> {
        let Some(family) = family else {
            return Ok(PRESETS.to_vec());
        };
        let wanted = match family {
            "preisach" => Family::Preisach,
            "grains" => Family::Grains,
            _ => {
                return Err(BindError::from(Error::InvalidInput(format!(
                    "unknown plant family '{family}', expected preisach or grains"
                ))))
            }
        };
        let mut names = Vec::new();
        for name in PRESETS {
            if PlantParams::preset(name)?.family() == wanted {
                names.push(name);
            }
        }
        Ok(names)
    }

    /// The parameters of a preset, as a dict.
    #[staticmethod]
    fn preset_params<'py>(py: Python<'py>, name: &str) -> Result<Bound<'py, PyDict>> {
        params_dict(py, &PlantParams::preset(name)?)
    }

    /// This plant's parameters, as a dict.
    fn params<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyDict>> {
        params_dict(py, self.inner.params())
    }

    /// Advances by `dt` s at input `current_a` (A for the default current drive; V, a duty
    /// of `supply_v` or W for `input` "voltage", "pwm", "power") and returns the sample (a
    /// dict). A non-finite input counts as 0 and sets `input_fault`.
    #[pyo3(signature = (current_a, dt, input="current", supply_v=0.0))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        current_a: f64,
        dt: f64,
        input: &str,
        supply_v: f64,
    ) -> Result<Bound<'py, PyDict>> {
        let d = crate::thermal::drive(input, supply_v)?;
        let s = self.inner.step_drive(d, current_a, dt);
        sample_dict(py, &s)
    }

    /// One step of `dt` per input (a sequence or a 1-D float array; the drive as in `step`),
    /// with the GIL released; returns a dict of NumPy arrays, one per sample field.
    #[pyo3(signature = (currents, dt, input="current", supply_v=0.0))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        currents: &Bound<'py, PyAny>,
        dt: f64,
        input: &str,
        supply_v: f64,
    ) -> Result<Bound<'py, PyDict>> {
        let drive = crate::thermal::drive(input, supply_v)?;
        let currents: Vec<f64> = match currents.extract::<PyReadonlyArray1<'py, f64>>() {
            Ok(a) => a.as_array().iter().copied().collect(),
            Err(_) => currents.extract()?,
        };
        let inner = &mut self.inner;
        let samples = py.detach(|| {
            currents
                .iter()
                .map(|&u| inner.step_drive(drive, u, dt))
                .collect::<Vec<_>>()
        });
        let d = PyDict::new(py);
        let column = |f: fn(&PlantSample) -> f64| -> Vec<f64> { samples.iter().map(f).collect() };
        d.set_item("t", PyArray1::from_vec(py, column(|s| s.t)))?;
        d.set_item("strain", PyArray1::from_vec(py, column(|s| s.strain)))?;
        d.set_item(
            "strain_true",
            PyArray1::from_vec(py, column(|s| s.strain_true)),
        )?;
        d.set_item(
            "temperature_true_c",
            PyArray1::from_vec(py, column(|s| s.temperature_true_c)),
        )?;
        d.set_item("current_a", PyArray1::from_vec(py, column(|s| s.current_a)))?;
        d.set_item(
            "current_true_a",
            PyArray1::from_vec(py, column(|s| s.current_true_a)),
        )?;
        d.set_item("voltage_v", PyArray1::from_vec(py, column(|s| s.voltage_v)))?;
        d.set_item(
            "resistance_true_ohm",
            PyArray1::from_vec(py, column(|s| s.resistance_true_ohm)),
        )?;
        d.set_item("xi", PyArray1::from_vec(py, column(|s| s.xi)))?;
        d.set_item("stress_pa", PyArray1::from_vec(py, column(|s| s.stress_pa)))?;
        d.set_item(
            "cooling_factor",
            PyArray1::from_vec(py, column(|s| s.cooling_factor)),
        )?;
        let faults: Vec<bool> = samples.iter().map(|s| s.input_fault).collect();
        d.set_item("input_fault", PyArray1::from_vec(py, faults))?;
        Ok(d)
    }

    /// The whole state as a JSON string (restores bit for bit).
    fn snapshot(&self) -> String {
        self.inner.snapshot()
    }

    /// Replaces the whole state with one written by `snapshot()`.
    fn restore(&mut self, text: &str) -> Result<()> {
        self.inner = Plant::from_snapshot(text)?;
        Ok(())
    }

    /// A new plant from a `snapshot()` string.
    #[staticmethod]
    fn from_snapshot(text: &str) -> Result<Self> {
        Ok(Self {
            inner: Plant::from_snapshot(text)?,
        })
    }

    /// An independent copy of this plant (same state, same random streams).
    fn copy(&self) -> Self {
        Self {
            inner: self.inner.clone(),
        }
    }

    /// At plant time `t`, sets the convection multiplier to `factor` (1 = tube on) with a
    /// slow random fluctuation of relative RMS `fluctuation_rms`.
    #[pyo3(signature = (t, factor, fluctuation_rms=0.0))]
    fn schedule_cooling(&mut self, t: f64, factor: f64, fluctuation_rms: f64) -> Result<()> {
        self.inner.schedule(
            t,
            Disturbance::Cooling {
                factor,
                fluctuation_rms,
            },
        )?;
        Ok(())
    }

    /// At plant time `t`, changes the spring pre-tension by `delta_n` newtons.
    fn schedule_load(&mut self, t: f64, delta_n: f64) -> Result<()> {
        self.inner.schedule(t, Disturbance::Load { delta_n })?;
        Ok(())
    }

    /// Sets the convection multiplier now (see `schedule_cooling`).
    #[pyo3(signature = (factor, fluctuation_rms=0.0))]
    fn set_cooling(&mut self, factor: f64, fluctuation_rms: f64) -> Result<()> {
        self.inner.apply(Disturbance::Cooling {
            factor,
            fluctuation_rms,
        })?;
        Ok(())
    }

    /// Changes the spring pre-tension by `delta_n` newtons now.
    fn add_load(&mut self, delta_n: f64) -> Result<()> {
        self.inner.apply(Disturbance::Load { delta_n })?;
        Ok(())
    }

    /// The scheduled events, applied or not, as `(t, kind, value, fluctuation_rms)` with kind
    /// `"cooling"` (value = factor) or `"load"` (value = delta_n, fluctuation 0).
    fn events(&self) -> Vec<(f64, &'static str, f64, f64)> {
        self.inner
            .events()
            .iter()
            .map(|e| match e.disturbance {
                Disturbance::Cooling {
                    factor,
                    fluctuation_rms,
                } => (e.t, "cooling", factor, fluctuation_rms),
                Disturbance::Load { delta_n } => (e.t, "load", delta_n, 0.0),
            })
            .collect()
    }

    /// Plant time, s.
    #[getter]
    fn t(&self) -> f64 {
        self.inner.time()
    }

    /// True wire temperature, C.
    #[getter]
    fn temperature_c(&self) -> f64 {
        self.inner.temperature_c()
    }

    /// Martensite fraction.
    #[getter]
    fn xi(&self) -> f64 {
        self.inner.xi()
    }

    /// True strain, fraction.
    #[getter]
    fn strain_true(&self) -> f64 {
        self.inner.strain_true()
    }

    /// Spring pre-tension in effect, N.
    #[getter]
    fn spring_force_n(&self) -> f64 {
        self.inner.spring_force_n()
    }

    /// Convection multiplier in effect.
    #[getter]
    fn cooling_factor(&self) -> f64 {
        self.inner.cooling_factor()
    }

    /// The plant family: "preisach" (Liang-Rogers branches on a Preisach memory) or "grains"
    /// (a wire of many grains; docs/plant.md).
    #[getter]
    fn family(&self) -> &'static str {
        self.inner.family().name()
    }

    /// Number of grains (0 in the Preisach family).
    #[getter]
    fn grain_count(&self) -> usize {
        self.inner.grains().map_or(0, |g| g.count())
    }

    /// Number of open minor loops in the hysteresis memory (the Preisach family's; 0 for
    /// grains).
    #[getter]
    fn memory_loops(&self) -> usize {
        self.inner.hysteresis().loops()
    }

    fn __repr__(&self) -> String {
        format!(
            "Plant(t={:.3}, temperature_c={:.3}, xi={:.4})",
            self.inner.time(),
            self.inner.temperature_c(),
            self.inner.xi()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> Result<()> {
    m.add_class::<PyPlant>()?;
    Ok(())
}
