//! `ThermalParams`: the wire's thermal model (2.18), (2.19), (2.38).

use crate::errors::{BindError, Result};
use pyo3::prelude::*;
use smactl_core::thermal::{Drive, ThermalParams};
use smactl_core::Error;

/// Thermal parameters of one wire (Table 2.1 by default) and the model built on them.
#[pyclass(name = "ThermalParams", module = "smactl._core", from_py_object)]
#[derive(Clone)]
pub struct PyThermalParams {
    pub inner: ThermalParams,
}

#[pymethods]
impl PyThermalParams {
    #[new]
    #[pyo3(signature = (mass_g=0.03166, cp_j_per_g_k=0.8368, length_m=0.1, diameter_m=0.254e-3,
                        ambient_c=21.0, h0=55.0, h2=6e-5, resistance_ohm=2.0,
                        latent_heat_j_per_g=0.0, input="current", supply_v=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        mass_g: f64,
        cp_j_per_g_k: f64,
        length_m: f64,
        diameter_m: f64,
        ambient_c: f64,
        h0: f64,
        h2: f64,
        resistance_ohm: f64,
        latent_heat_j_per_g: f64,
        input: &str,
        supply_v: f64,
    ) -> Result<Self> {
        let inner = ThermalParams {
            mass_g,
            cp_j_per_g_k,
            length_m,
            diameter_m,
            ambient_c,
            h0,
            h2,
            resistance_ohm,
            latent_heat_j_per_g,
            input: drive(input, supply_v)?,
        };
        inner
            .validate()
            .map_err(|m| BindError::from(Error::InvalidInput(m)))?;
        Ok(Self { inner })
    }

    /// Table 2.1 of the thesis.
    #[staticmethod]
    fn thesis() -> Self {
        Self {
            inner: ThermalParams::thesis(),
        }
    }

    #[getter]
    fn mass_g(&self) -> f64 {
        self.inner.mass_g
    }
    #[getter]
    fn cp_j_per_g_k(&self) -> f64 {
        self.inner.cp_j_per_g_k
    }
    #[getter]
    fn length_m(&self) -> f64 {
        self.inner.length_m
    }
    #[getter]
    fn diameter_m(&self) -> f64 {
        self.inner.diameter_m
    }
    #[getter]
    fn ambient_c(&self) -> f64 {
        self.inner.ambient_c
    }
    #[getter]
    fn h0(&self) -> f64 {
        self.inner.h0
    }
    #[getter]
    fn h2(&self) -> f64 {
        self.inner.h2
    }
    #[getter]
    fn resistance_ohm(&self) -> f64 {
        self.inner.resistance_ohm
    }
    #[getter]
    fn latent_heat_j_per_g(&self) -> f64 {
        self.inner.latent_heat_j_per_g
    }

    /// The input kind: "current", "voltage", "pwm" or "power".
    #[getter]
    fn input(&self) -> &'static str {
        self.inner.input.kind.as_str()
    }
    /// Supply voltage of a PWM input, V (0 for the other kinds).
    #[getter]
    fn supply_v(&self) -> f64 {
        self.inner.input.supply_v
    }
    /// The unit of the input: "A", "V", "duty" or "W".
    #[getter]
    fn input_unit(&self) -> &'static str {
        self.inner.input.kind.unit()
    }

    /// The same wire driven by another input (`supply_v` for "pwm").
    #[pyo3(signature = (input, supply_v=0.0))]
    fn with_input(&self, input: &str, supply_v: f64) -> Result<Self> {
        Ok(Self {
            inner: self.inner.with_input(drive(input, supply_v)?),
        })
    }

    /// Electrical power (W) the input `u` delivers into `r` ohm.
    fn power(&self, u: f64, r: f64) -> f64 {
        self.inner.input.power(u, r)
    }

    /// dP/du at `u`, `r`.
    fn dpower_du(&self, u: f64, r: f64) -> f64 {
        self.inner.input.dpower_du(u, r)
    }

    /// The input that delivers `p` W into `r` ohm.
    fn input_for_power(&self, p: f64, r: f64) -> f64 {
        self.inner.input.input_for_power(p, r)
    }

    /// The current (A) through `r` that delivers the same power as the input `u`.
    fn equivalent_current(&self, u: f64, r: f64) -> f64 {
        self.inner.input.equivalent_current(u, r)
    }

    /// The share of a heat-only step `dt_free` the wire keeps while its strain moves by `dy`
    /// over a cold-to-hot span `span` (latent heat; 1 without it).
    fn latent_factor(&self, dt_free: f64, dy: f64, span: f64) -> f64 {
        self.inner.latent_factor(dt_free, dy, span)
    }

    /// dT/dt of (2.18), C/s.
    fn derivative(&self, t: f64, u: f64, r: f64) -> f64 {
        self.inner.derivative(t, u, r)
    }

    /// One step of (2.38).
    fn step(&self, t: f64, u: f64, r: f64, ts: f64) -> f64 {
        self.inner.step(t, u, r, ts)
    }

    /// `(T(k+1), dT(k+1)/dT(k), dT(k+1)/du(k))`.
    fn step_partials(&self, t: f64, u: f64, r: f64, ts: f64) -> (f64, f64, f64) {
        self.inner.step_partials(t, u, r, ts)
    }

    /// Temperature where Joule heating balances convection at current `u`.
    fn steady_state(&self, u: f64, r: f64) -> f64 {
        self.inner.steady_state(u, r)
    }

    /// Current that holds the wire at temperature `t`.
    fn steady_current(&self, t: f64, r: f64) -> f64 {
        self.inner.steady_current(t, r)
    }

    /// The parameters as a JSON object string (model-file form).
    fn to_json(&self) -> String {
        serde_json::to_string(&self.inner).unwrap_or_default()
    }

    /// Parses the JSON object written by `to_json`; unknown or missing keys are errors.
    #[staticmethod]
    fn from_json(text: &str) -> Result<Self> {
        let inner: ThermalParams = serde_json::from_str(text)
            .map_err(|e| BindError::from(Error::Model(format!("thermal parameters: {e}"))))?;
        inner
            .validate()
            .map_err(|m| BindError::from(Error::Model(m)))?;
        Ok(Self { inner })
    }

    fn __repr__(&self) -> String {
        format!("ThermalParams({:?})", self.inner)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}

/// The drive named `kind` with `supply_v` (PWM only), or an `InvalidInputError` naming it.
pub fn drive(kind: &str, supply_v: f64) -> Result<Drive> {
    Drive::parse(kind, supply_v).map_err(|m| BindError::from(Error::InvalidInput(m)))
}

pub fn register(m: &Bound<'_, PyModule>) -> Result<()> {
    m.add_class::<PyThermalParams>()?;
    Ok(())
}
