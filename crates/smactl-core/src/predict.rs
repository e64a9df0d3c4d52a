//! Predictions of a recorded run (`smactl predict`): the open-loop model, the adaptive model's
//! one-step prediction with its output correction, and its N-step prediction (the MPC's, N its
//! horizon), over the recorded input.
//!
//! Two controllers follow the record in open-loop mode, each fed the recorded command of every
//! period (so the thermal estimate integrates what was applied) and the recorded strain,
//! resistance and validity: one with the given settings (adaptation, corrections, output
//! correction as configured), one with every use of the measurement off (no adaptation, no
//! temperature or convection correction, no bias): the open-loop model. The current limits are
//! widened to hold every recorded command and the temperature cut is lifted, so that neither
//! changes what the record applied. Not the hot path: one allocation per call for the rows.

use crate::controller::{Controller, ControllerSettings, Mode, Preview, StepInput};
use crate::correction::CorrectionMode;
use crate::error::Error;
use crate::model::ModelFile;
use crate::mpc::N2_MAX;

/// One recorded period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedPeriod {
    /// Measured strain y(k).
    pub strain: f64,
    /// Measured resistance V/I, ohms (NaN: the model's).
    pub resistance_ohm: f64,
    /// Whether the sample was valid in the recording.
    pub valid: bool,
    /// The current commanded at k (applied during k..k+1), A; NaN counts as 0.
    pub command_a: f64,
}

/// The predictions of one period's strain, each made before it was measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Predicted {
    /// The open-loop model (the offline NPM on the heat-only estimate).
    pub open_loop: f64,
    /// The adaptive model before its update, without the output correction.
    pub model: f64,
    /// The adaptive model's one-step prediction with the output correction.
    pub one_step: f64,
    /// The prediction made `n` periods before (NaN for the first `n`).
    pub n_step: f64,
    /// The temperature estimate of the adaptive controller, C.
    pub temperature_c: f64,
    /// True when the lost-model test reset the adapted model at this period.
    pub lost: bool,
    /// True when the adapted model was reset at this period (by either test).
    pub reset: bool,
}

/// The open-loop settings of [`predict_record`]: `s` with every use of the measurement off.
pub fn open_loop_settings(s: &ControllerSettings) -> ControllerSettings {
    let mut o = *s;
    o.adapt = false;
    o.temperature_gain = 0.0;
    o.temperature_gain_held = Some(0.0);
    o.convection_gain = 0.0;
    o.bias_gain = 0.0;
    o.correction.mode = CorrectionMode::Bias;
    o.correction.lost_window = 0;
    o
}

/// Predicts every period of `record` (see the module docs); `n` is the horizon of the N-step
/// prediction (1 to [`N2_MAX`]).
pub fn predict_record(
    model: &ModelFile,
    settings: &ControllerSettings,
    record: &[RecordedPeriod],
    n: usize,
) -> Result<Vec<Predicted>, Error> {
    if !(1..=N2_MAX).contains(&n) {
        return Err(Error::InvalidInput(format!(
            "predict: the horizon must be 1 to {N2_MAX} periods, got {n}"
        )));
    }
    let command = |p: &RecordedPeriod| {
        if p.command_a.is_finite() {
            p.command_a.max(0.0)
        } else {
            0.0
        }
    };
    let top = record.iter().map(command).fold(0.0, f64::max);
    let mut s = *settings;
    s.u_max_a = s.u_max_a.max(top);
    s.temperature_limit_c = f64::MAX;
    s.temperature_resume_c = f64::MAX / 2.0;
    let s = s.validated()?;
    let mut adaptive = Controller::new(model, s)?;
    let mut open = Controller::new(model, open_loop_settings(&s))?;
    adaptive.set_mode(Mode::OpenLoop);
    open.set_mode(Mode::OpenLoop);
    let currents: Vec<f64> = record.iter().map(command).collect();
    let mut rows = vec![
        Predicted {
            open_loop: f64::NAN,
            model: f64::NAN,
            one_step: f64::NAN,
            n_step: f64::NAN,
            temperature_c: f64::NAN,
            lost: false,
            reset: false,
        };
        record.len()
    ];
    let mut ahead = vec![0.0; n];
    for (k, p) in record.iter().enumerate() {
        let x = StepInput {
            strain: p.strain,
            setpoint: f64::NAN,
            preview: Preview::NONE,
            resistance_ohm: p.resistance_ohm,
            valid: p.valid,
            open_loop_a: currents[k],
            latency_s: f64::NAN,
        };
        let o = open.step(&x);
        let a = adaptive.step(&x);
        let row = &mut rows[k];
        row.open_loop = o.strain_pred_offline;
        row.model = a.strain_pred;
        row.one_step = if k == 0 {
            f64::NAN
        } else {
            a.strain_pred_corrected
        };
        row.temperature_c = a.temperature_c;
        row.lost = a.model_lost;
        row.reset = a.model_reset;
        if let Some(target) = rows.get_mut(k + n) {
            adaptive.predict_ahead(
                a.temperature_c,
                p.resistance_ohm,
                &currents[k..],
                &mut ahead,
            );
            target.n_step = ahead[n - 1];
        }
    }
    Ok(rows)
}
