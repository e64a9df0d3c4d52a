//! `Controller` (one actuator) and `ControllerBank` (many, one call per period): the whole
//! control step of smactl-core with the GIL released.

use crate::errors::{BindError, Result};
use crate::record::{output_columns, output_dict};
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use smactl_core::controller::{Controller, ControllerSettings, Mode, Preview, StepInput};
use smactl_core::model::ModelFile;
use smactl_core::pid::{PidGains, PidSettings};
use smactl_core::Error;
use std::time::Instant;

/// Builds one controller from model-file JSON, a preset name and optional settings JSON.
fn build(model_json: &str, settings_json: Option<&str>, preset: &str) -> Result<Controller> {
    let model = ModelFile::from_json(model_json)?;
    let base = ControllerSettings::preset(preset)?;
    let settings = match settings_json {
        Some(text) => ControllerSettings::from_json_over(&base, text)?,
        None => base,
    };
    Ok(Controller::new(&model, settings)?)
}

/// Controller settings of a preset merged with a JSON patch, as JSON (validated).
#[pyfunction]
#[pyo3(signature = (preset="default", patch=None))]
fn controller_settings(preset: &str, patch: Option<&str>) -> Result<String> {
    let base = ControllerSettings::preset(preset)?;
    let s = match patch {
        Some(p) => ControllerSettings::from_json_over(&base, p)?,
        None => base.validated()?,
    };
    serde_json::to_string(&s).map_err(|e| BindError::from(Error::InvalidInput(e.to_string())))
}

/// New PID gains for `c` (JSON object, any of `kp`, `ti`, `td`, `n_filter`, `tt`), bumpless;
/// the PID settings in force after, as a dict.
fn retune<'py>(py: Python<'py>, c: &mut Controller, gains_json: &str) -> Result<Bound<'py, PyAny>> {
    let gains = PidGains::from_json(gains_json)?;
    let new = c.set_pid_gains(&gains)?;
    pid_dict(py, &new)
}

fn pid_dict<'py>(py: Python<'py>, s: &PidSettings) -> Result<Bound<'py, PyAny>> {
    let text =
        serde_json::to_string(s).map_err(|e| BindError::from(Error::Model(e.to_string())))?;
    crate::settings::text_to_py(py, &text)
}

fn snapshot_of(c: &Controller) -> String {
    serde_json::to_string(c).unwrap_or_default()
}

fn restore_from(text: &str) -> Result<Controller> {
    serde_json::from_str(text)
        .map_err(|e| BindError::from(Error::Model(format!("controller snapshot: {e}"))))
}

/// One actuator's controller: thermal estimate, ANPM, LM MPC, PID, safety.
#[pyclass(name = "Controller", module = "smactl._core")]
pub struct PyController {
    inner: Controller,
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (model_json, settings_json=None, preset="default"))]
    fn new(model_json: &str, settings_json: Option<&str>, preset: &str) -> Result<Self> {
        Ok(Self {
            inner: build(model_json, settings_json, preset)?,
        })
    }

    /// One control step; returns the command and the diagnostics (see `StepOutput`).
    /// `preview`: the setpoints of the next periods (the MPC's reference over its horizon);
    /// `latency_s`: how old the strain reading is (a camera's frame; NaN: not known).
    #[pyo3(signature = (strain, setpoint, resistance_ohm=f64::NAN, valid=true, open_loop_a=f64::NAN, preview=None, latency_s=f64::NAN))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        strain: f64,
        setpoint: f64,
        resistance_ohm: f64,
        valid: bool,
        open_loop_a: f64,
        preview: Option<Vec<f64>>,
        latency_s: f64,
    ) -> Result<Bound<'py, PyDict>> {
        let x = StepInput {
            preview: preview.map_or(Preview::NONE, |v| Preview::from_slice(&v)),
            strain,
            setpoint,
            resistance_ohm,
            valid,
            open_loop_a,
            latency_s,
        };
        let c = &mut self.inner;
        let (o, us) = py.detach(|| {
            let start = Instant::now();
            let o = c.step(&x);
            (o, start.elapsed().as_secs_f64() * 1e6)
        });
        output_dict(py, &o, us)
    }

    /// `"mpc"`, `"pid"` or `"open-loop"`.
    #[getter]
    fn get_mode(&self) -> &'static str {
        self.inner.mode().as_str()
    }

    #[setter]
    fn set_mode(&mut self, mode: &str) -> Result<()> {
        self.inner.set_mode(Mode::parse(mode)?);
        Ok(())
    }

    /// Restarts at `t0` (default: ambient) on the major loop with the offline model.
    #[pyo3(signature = (t0=None))]
    fn reset(&mut self, t0: Option<f64>) {
        let t0 = t0.unwrap_or(self.inner.thermal().ambient_c);
        self.inner.reset(t0);
    }

    /// The cap on the command (None: none), A: the output ramp after a cleared fault.
    #[getter]
    fn get_current_cap_a(&self) -> Option<f64> {
        Some(self.inner.current_cap()).filter(|c| c.is_finite())
    }

    #[setter]
    fn set_current_cap_a(&mut self, cap: Option<f64>) {
        self.inner.set_current_cap(cap.unwrap_or(f64::NAN));
    }

    /// Estimated temperature, C.
    #[getter]
    fn temperature_c(&self) -> f64 {
        self.inner.temperature()
    }

    /// The settings in force, as JSON.
    fn settings_json(&self) -> String {
        serde_json::to_string(self.inner.settings()).unwrap_or_default()
    }

    /// New PID gains (JSON: any of `kp`, `ti`, `td`, `n_filter`, `tt`), bumpless in `pid`
    /// mode; returns the PID settings in force. Refused gains change nothing.
    fn set_pid_gains<'py>(
        &mut self,
        py: Python<'py>,
        gains_json: &str,
    ) -> Result<Bound<'py, PyAny>> {
        retune(py, &mut self.inner, gains_json)
    }

    /// The PID settings in force, as a dict.
    fn pid_settings<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyAny>> {
        pid_dict(py, &self.inner.settings().pid)
    }

    /// The whole controller state as JSON; `restore` continues bit for bit.
    fn snapshot(&self) -> String {
        snapshot_of(&self.inner)
    }

    /// Restores a state written by `snapshot`.
    fn restore(&mut self, text: &str) -> Result<()> {
        self.inner = restore_from(text)?;
        Ok(())
    }
}

/// Several actuators stepped in one call (GIL released), inputs and outputs as NumPy arrays.
#[pyclass(name = "ControllerBank", module = "smactl._core")]
pub struct PyControllerBank {
    inner: Vec<Controller>,
}

#[pymethods]
impl PyControllerBank {
    /// `models`: model-file JSON per actuator; `settings`: settings JSON (or None) per actuator.
    #[new]
    #[pyo3(signature = (models, settings=None, preset="default"))]
    fn new(
        models: Vec<String>,
        settings: Option<Vec<Option<String>>>,
        preset: &str,
    ) -> Result<Self> {
        let settings = settings.unwrap_or_else(|| vec![None; models.len()]);
        if settings.len() != models.len() {
            return Err(BindError::from(Error::InvalidInput(format!(
                "{} models but {} settings",
                models.len(),
                settings.len()
            ))));
        }
        let inner = models
            .iter()
            .zip(&settings)
            .map(|(m, s)| build(m, s.as_deref(), preset))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Steps every actuator. Arrays of length `len(bank)`; returns a dict of arrays (fault
    /// and mode as lists of codes). `preview`: a `(len(bank), P)` array of the next periods'
    /// setpoints per actuator, NaN-padded (a row of NaN: no preview). `latency_s`: how old
    /// each strain reading is (a camera's frame; None or NaN: not known).
    #[pyo3(signature = (strain, setpoint, resistance_ohm, valid, open_loop_a, preview=None, latency_s=None))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        strain: PyReadonlyArray1<'py, f64>,
        setpoint: PyReadonlyArray1<'py, f64>,
        resistance_ohm: PyReadonlyArray1<'py, f64>,
        valid: PyReadonlyArray1<'py, bool>,
        open_loop_a: PyReadonlyArray1<'py, f64>,
        preview: Option<PyReadonlyArray2<'py, f64>>,
        latency_s: Option<PyReadonlyArray1<'py, f64>>,
    ) -> Result<Bound<'py, PyDict>> {
        let n = self.inner.len();
        let latency = latency_s.as_ref().map(|a| a.as_slice()).transpose()?;
        let previews: Vec<Preview> = match &preview {
            None => vec![Preview::NONE; n],
            Some(p) => {
                let a = p.as_array();
                if a.nrows() != n {
                    return Err(BindError::from(Error::InvalidInput(format!(
                        "preview must have {n} rows (one per actuator), got {}",
                        a.nrows()
                    ))));
                }
                // A C-ordered array's rows are slices: no copy per actuator and period.
                a.rows()
                    .into_iter()
                    .map(|r| match r.as_slice() {
                        Some(v) => Preview::from_slice(v),
                        None => Preview::from_slice(&r.to_vec()),
                    })
                    .collect()
            }
        };
        let arrays = [
            strain.as_slice()?,
            setpoint.as_slice()?,
            resistance_ohm.as_slice()?,
            open_loop_a.as_slice()?,
        ];
        let valid = valid.as_slice()?;
        let latency_ok = latency.is_none_or(|a| a.len() == n);
        if arrays.iter().any(|a| a.len() != n) || valid.len() != n || !latency_ok {
            return Err(BindError::from(Error::InvalidInput(format!(
                "every input array must have length {n}"
            ))));
        }
        let inputs: Vec<StepInput> = (0..n)
            .map(|i| StepInput {
                preview: previews[i],
                strain: arrays[0][i],
                setpoint: arrays[1][i],
                resistance_ohm: arrays[2][i],
                valid: valid[i],
                open_loop_a: arrays[3][i],
                latency_s: latency.map_or(f64::NAN, |a| a[i]),
            })
            .collect();
        let ctrls = &mut self.inner;
        let (outs, times) = py.detach(|| {
            let mut outs = Vec::with_capacity(n);
            let mut times = Vec::with_capacity(n);
            for (c, x) in ctrls.iter_mut().zip(&inputs) {
                let start = Instant::now();
                outs.push(c.step(x));
                times.push(start.elapsed().as_secs_f64() * 1e6);
            }
            (outs, times)
        });
        output_columns(py, &outs, times)
    }

    /// Mode of actuator `i`.
    fn mode(&self, i: usize) -> Result<&'static str> {
        Ok(self.get(i)?.mode().as_str())
    }

    /// Sets the mode of actuator `i`.
    fn set_mode(&mut self, i: usize, mode: &str) -> Result<()> {
        let m = Mode::parse(mode)?;
        self.get_mut(i)?.set_mode(m);
        Ok(())
    }

    /// Restarts actuator `i` at `t0` (default: ambient).
    #[pyo3(signature = (i, t0=None))]
    fn reset(&mut self, i: usize, t0: Option<f64>) -> Result<()> {
        let c = self.get_mut(i)?;
        let t0 = t0.unwrap_or(c.thermal().ambient_c);
        c.reset(t0);
        Ok(())
    }

    /// Caps actuator `i`'s command at `cap` A from its next step on (None: no cap), e.g. the
    /// output ramp after a cleared fault; a replaced controller starts without one.
    #[pyo3(signature = (i, cap=None))]
    fn set_current_cap(&mut self, i: usize, cap: Option<f64>) -> Result<()> {
        self.get_mut(i)?.set_current_cap(cap.unwrap_or(f64::NAN));
        Ok(())
    }

    /// Replaces actuator `i` by a new controller (reload); the others keep running.
    #[pyo3(signature = (i, model_json, settings_json=None, preset="default"))]
    fn replace(
        &mut self,
        i: usize,
        model_json: &str,
        settings_json: Option<&str>,
        preset: &str,
    ) -> Result<()> {
        let c = build(model_json, settings_json, preset)?;
        *self.get_mut(i)? = c;
        Ok(())
    }

    /// New PID gains for actuator `i` (see `Controller.set_pid_gains`); the settings in force.
    fn set_pid_gains<'py>(
        &mut self,
        py: Python<'py>,
        i: usize,
        gains_json: &str,
    ) -> Result<Bound<'py, PyAny>> {
        retune(py, self.get_mut(i)?, gains_json)
    }

    /// The PID settings in force for actuator `i`, as a dict.
    fn pid_settings<'py>(&self, py: Python<'py>, i: usize) -> Result<Bound<'py, PyAny>> {
        pid_dict(py, &self.get(i)?.settings().pid)
    }

    /// Snapshot of actuator `i` (JSON).
    fn snapshot(&self, i: usize) -> Result<String> {
        Ok(snapshot_of(self.get(i)?))
    }

    /// Restores actuator `i` from a snapshot.
    fn restore(&mut self, i: usize, text: &str) -> Result<()> {
        let c = restore_from(text)?;
        *self.get_mut(i)? = c;
        Ok(())
    }
}

impl PyControllerBank {
    fn get(&self, i: usize) -> Result<&Controller> {
        let n = self.inner.len();
        self.inner.get(i).ok_or_else(|| {
            BindError::from(Error::InvalidInput(format!(
                "actuator index {i} out of range 0..{n}"
            )))
        })
    }

    fn get_mut(&mut self, i: usize) -> Result<&mut Controller> {
        let n = self.inner.len();
        self.inner.get_mut(i).ok_or_else(|| {
            BindError::from(Error::InvalidInput(format!(
                "actuator index {i} out of range 0..{n}"
            )))
        })
    }
}

/// The predictions of a recorded run (`smactl_core::predict::predict_record`): arrays
/// `open_loop`, `model`, `one_step`, `n_step`, `temperature_c` (float) and `lost`, `reset`
/// (bool), one element per period. The inputs are equal-length arrays; `n` is the N-step
/// horizon (periods). Releases the GIL.
#[pyfunction]
#[pyo3(signature = (model_json, strain, resistance_ohm, valid, command_a, n, settings_json=None, preset="default"))]
#[allow(clippy::too_many_arguments)]
fn predict_record<'py>(
    py: Python<'py>,
    model_json: &str,
    strain: PyReadonlyArray1<'py, f64>,
    resistance_ohm: PyReadonlyArray1<'py, f64>,
    valid: PyReadonlyArray1<'py, bool>,
    command_a: PyReadonlyArray1<'py, f64>,
    n: usize,
    settings_json: Option<&str>,
    preset: &str,
) -> Result<Bound<'py, PyDict>> {
    use smactl_core::predict::{self, RecordedPeriod};
    let model = ModelFile::from_json(model_json)?;
    let base = ControllerSettings::preset(preset)?;
    let settings = match settings_json {
        Some(text) => ControllerSettings::from_json_over(&base, text)?,
        None => base,
    };
    let (y, r, v, u) = (
        strain.as_slice()?,
        resistance_ohm.as_slice()?,
        valid.as_slice()?,
        command_a.as_slice()?,
    );
    if r.len() != y.len() || v.len() != y.len() || u.len() != y.len() {
        return Err(BindError::from(Error::InvalidInput(format!(
            "predict: {} strains, {} resistances, {} valid flags, {} commands",
            y.len(),
            r.len(),
            v.len(),
            u.len()
        ))));
    }
    let record: Vec<RecordedPeriod> = (0..y.len())
        .map(|k| RecordedPeriod {
            strain: y[k],
            resistance_ohm: r[k],
            valid: v[k],
            command_a: u[k],
        })
        .collect();
    let rows = py.detach(|| predict::predict_record(&model, &settings, &record, n))?;
    let d = PyDict::new(py);
    type Num = fn(&predict::Predicted) -> f64;
    let numbers: [(&str, Num); 5] = [
        ("open_loop", |p| p.open_loop),
        ("model", |p| p.model),
        ("one_step", |p| p.one_step),
        ("n_step", |p| p.n_step),
        ("temperature_c", |p| p.temperature_c),
    ];
    for (key, f) in numbers {
        d.set_item(key, PyArray1::from_vec(py, rows.iter().map(f).collect()))?;
    }
    type Flag = fn(&predict::Predicted) -> bool;
    let flags: [(&str, Flag); 2] = [("lost", |p| p.lost), ("reset", |p| p.reset)];
    for (key, f) in flags {
        d.set_item(key, PyArray1::from_vec(py, rows.iter().map(f).collect()))?;
    }
    Ok(d)
}

/// Two float arrays returned together.
type ArrayPair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// The trend output correction alone (`smactl_core::correction::Trend`) over a sequence:
/// per sample `k`, the one-step prediction made before `y[k]` from `model_prior[k]`, then the
/// update with `y[k]` and `model_next[k]` (the model where the next step starts). Returns the
/// predictions and the noise variance estimate after each sample. `settings_json`: the
/// `correction` table's keys (JSON), over its defaults.
#[pyfunction]
#[pyo3(signature = (y, model_prior, model_next, settings_json=None))]
fn trend_filter<'py>(
    py: Python<'py>,
    y: PyReadonlyArray1<'py, f64>,
    model_prior: PyReadonlyArray1<'py, f64>,
    model_next: PyReadonlyArray1<'py, f64>,
    settings_json: Option<&str>,
) -> Result<ArrayPair<'py>> {
    use smactl_core::correction::{CorrectionSettings, Trend};
    let s: CorrectionSettings = match settings_json {
        Some(t) => serde_json::from_str(t).map_err(|e| {
            BindError::from(Error::InvalidInput(format!("controller.correction: {e}")))
        })?,
        None => CorrectionSettings::default(),
    };
    s.validate()?;
    let (y, mp, mn) = (
        y.as_slice()?,
        model_prior.as_slice()?,
        model_next.as_slice()?,
    );
    if mp.len() != y.len() || mn.len() != y.len() {
        return Err(BindError::from(Error::InvalidInput(format!(
            "trend_filter: {} samples, {} and {} model outputs",
            y.len(),
            mp.len(),
            mn.len()
        ))));
    }
    let mut f = Trend::new(&s);
    let (mut pred, mut var) = (Vec::with_capacity(y.len()), Vec::with_capacity(y.len()));
    for k in 0..y.len() {
        pred.push(f.predict(&s, mp[k]));
        f.update(&s, mp[k], mn[k], y[k]);
        var.push(f.noise_var);
    }
    Ok((PyArray1::from_vec(py, pred), PyArray1::from_vec(py, var)))
}

pub fn register(m: &Bound<'_, PyModule>) -> Result<()> {
    m.add_class::<PyController>()?;
    m.add_class::<PyControllerBank>()?;
    m.add(
        "CONTROLLER_PREVIEW_MAX",
        smactl_core::controller::PREVIEW_MAX,
    )?;
    m.add_function(wrap_pyfunction!(controller_settings, m)?)?;
    m.add_function(wrap_pyfunction!(predict_record, m)?)?;
    m.add_function(wrap_pyfunction!(trend_filter, m)?)?;
    Ok(())
}
