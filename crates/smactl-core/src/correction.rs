//! The output correction: how the measured strain feeds the model's prediction.
//!
//! The NPM (adapted or not) predicts the strain from the *estimated* temperature; its error is
//! mostly slow (a lagging estimate, a curve a little off) but it jumps where the NPM's minor
//! loops do not close (a wipe-out returns the output to the outer branch by up to 4e-3 strain
//! in one sample) and it is large against the wire's own motion in one period (on the
//! simulated wire at 30 ms: 5e-5 RMS per sample, where the model is off by 1e-3 to 4e-3). So a
//! one-step prediction from the model alone loses to persistence (next = last measured) by
//! 10x, and the thesis's one-step figure is reachable only when the measurement enters the
//! prediction.
//!
//! Two forms ([`CorrectionMode`]):
//! - `bias` (what the controller did before, the default): `bias += g (y - y_model - bias)`,
//!   a first-order filter of the model's error with a fixed gain; the prediction is
//!   `y_model(k+1) + bias(k)`;
//! - `trend`: a steady-state Kalman filter (an alpha-beta filter) of the strain with the
//!   model's increment as its input, `y_hat(k+1) = y_f(k) + s(k) + g clip(m(k+1) - m(k))`
//!   (`g` = [`CorrectionSettings::increment_gain`], 0 by default: measured, the model's
//!   one-period increment is worse than none on the simulated wires), where
//!   `y_f` is the filtered strain, `s` its rate beyond the model's, `m` the adapted model's
//!   output, and the clip (at `gate (|s| + sigma)`) drops the model's wipe-out jumps from the
//!   increment. Measurement `nu = y - y_hat`: `y_f = y_hat + alpha nu`, `s += beta nu`, with
//!   `alpha`, `beta` Kalata's steady-state gains of the white-acceleration model for the
//!   tracking index `lambda = accel / sigma` (`accel`: the RMS change of the wire's rate per
//!   sample beyond the model's, a setting; `sigma`: the strain noise, estimated on line from
//!   the measured strain's second differences, `E[(y(k) - 2 y(k-1) + y(k-2))^2] = 6 sigma^2`
//!   when the wire's own acceleration is small against its noise); `accel` itself follows the
//!   innovations' whiteness ([`CorrectionSettings::adapt_rate`]). As an output correction of
//!   the model, `bias = y_f + g s - m(k)`: the MPC's `y_p(k+j) = NPM(T(k+j)) + bias` is the
//!   filtered strain carried forward by the model's increments.
//!
//! Per step: a handful of flops, no allocation, no panic (non-finite inputs leave the state
//! unchanged). The state is `Copy` and serde.

#[cfg(test)]
mod tests;

use crate::error::Error;
use serde::{Deserialize, Serialize};

/// Which output correction the controller runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrectionMode {
    /// The first-order bias filter (`ControllerSettings::bias_gain`).
    Bias,
    /// The alpha-beta filter of the strain with the model's increment as input (module docs).
    Trend,
}

/// Settings of the output correction and of the lost-model test. Missing keys take the
/// [`Default`] values; unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CorrectionSettings {
    /// `bias` (the default: the controller as it was) or `trend`.
    pub mode: CorrectionMode,
    /// The trend filter's process noise to start from: RMS change per sample of the strain's
    /// rate beyond the model's increment, strain per sample^2. It then adapts (`adapt_rate`)
    /// within `[accel / 100, 100 accel]`.
    pub accel: f64,
    /// How fast `accel` follows the innovations' whiteness: `ln accel += adapt_rate nu(k)
    /// nu(k-1) / E[nu^2]` per sample (a filter too slow for the wire leaves innovations that
    /// follow each other, one too fast alternating ones). 0: fixed.
    pub adapt_rate: f64,
    /// Weight of the model's increment in the one-step prediction (0 to 1). 0: the filter's
    /// rate is the whole strain's, and the model's increments enter only beyond the first
    /// period (the MPC's horizon); 1: the rate is beyond the model's.
    pub increment_gain: f64,
    /// Time constant of the on-line noise estimate, samples.
    pub noise_samples: f64,
    /// Starting noise variance of the estimate, strain^2 (the camera's 4e-4 RMS).
    pub noise_var0: f64,
    /// The model's increment is clipped at `gate (|s| + sigma)` (its wipe-out jumps).
    pub gate: f64,
    /// Lost-model test: the adapted model is lost when, over this many valid samples
    /// (exponential window), its mean square one-step error (plus the noise variance) exceeds
    /// `lost_ratio` times the open-loop model's (plus the noise variance); it is then reset to
    /// the offline model. 0 (the default: on in `smactl predict`, 300): no test. Off in the
    /// controller's defaults so that the closed loop and the recorded fixtures stay as they
    /// were; on the simulated records the test fires 2-4 times per record at 300 / 4.
    pub lost_window: u32,
    /// See `lost_window`.
    pub lost_ratio: f64,
}

impl Default for CorrectionSettings {
    fn default() -> Self {
        Self {
            mode: CorrectionMode::Bias,
            accel: 1e-5,
            adapt_rate: 0.03,
            increment_gain: 0.0,
            noise_samples: 1000.0,
            noise_var0: 1.6e-7,
            gate: 3.0,
            lost_window: 0,
            lost_ratio: 4.0,
        }
    }
}

impl CorrectionSettings {
    /// Checks every field's domain; the error names the field and the value.
    pub fn validate(&self) -> Result<(), Error> {
        let checks = [
            ("accel", self.accel, self.accel > 0.0),
            ("adapt_rate", self.adapt_rate, self.adapt_rate >= 0.0),
            (
                "increment_gain",
                self.increment_gain,
                (0.0..=1.0).contains(&self.increment_gain),
            ),
            (
                "noise_samples",
                self.noise_samples,
                self.noise_samples >= 1.0,
            ),
            ("noise_var0", self.noise_var0, self.noise_var0 > 0.0),
            ("gate", self.gate, self.gate > 0.0),
            ("lost_ratio", self.lost_ratio, self.lost_ratio > 1.0),
        ];
        for (name, v, ok) in checks {
            if !(v.is_finite() && ok) {
                return Err(Error::InvalidInput(format!(
                    "controller.correction.{name}: got {v}, expected a finite number ({})",
                    match name {
                        "noise_samples" => ">= 1",
                        "lost_ratio" => "> 1",
                        "adapt_rate" => ">= 0",
                        "increment_gain" => "in [0, 1]",
                        _ => "> 0",
                    }
                )));
            }
        }
        Ok(())
    }
}

/// Window of the innovations' mean square in the whiteness adaptation, samples.
pub const WHITENESS_SAMPLES: f64 = 300.0;

/// Kalata's steady-state gains `(alpha, beta)` of the alpha-beta filter for the tracking
/// index `lambda = sigma_a / sigma_v` (white-acceleration model, one sample).
pub fn kalata_gains(lambda: f64) -> (f64, f64) {
    let lam = lambda.max(0.0);
    let r = (4.0 + lam - (8.0 * lam + lam * lam).sqrt()) / 4.0;
    let alpha = 1.0 - r * r;
    let beta = 2.0 * (2.0 - alpha) - 4.0 * (1.0 - alpha).sqrt();
    (alpha, beta)
}

/// The trend filter's state (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trend {
    /// Filtered strain `y_f(k)` (NaN before the first sample).
    #[serde(with = "crate::controller::nan_as_null")]
    pub level: f64,
    /// Rate beyond the model's increment, strain per sample.
    pub rate: f64,
    /// Estimated noise variance, strain^2.
    pub noise_var: f64,
    /// The process noise in force ([`CorrectionSettings::accel`], adapted).
    pub accel: f64,
    /// The last innovation (0 before the second sample).
    pub nu_prev: f64,
    /// Running mean square of the innovations (300 samples; from 0, so the first innovations
    /// adapt at once: on a closed-loop record from cold, starting it at `noise_var0` left the
    /// start's fast moves to a filter tuned for a still wire, one-step / persistence 0.86
    /// against 0.67 on the steps).
    pub nu_ms: f64,
    /// The adapted model's output at the last sample (after its update), `m(k)`.
    #[serde(with = "crate::controller::nan_as_null")]
    pub model: f64,
    /// The last two measured strains, for the noise estimate (NaN: none yet).
    #[serde(with = "crate::controller::nan_as_null")]
    pub y1: f64,
    /// See `y1`.
    #[serde(with = "crate::controller::nan_as_null")]
    pub y2: f64,
    /// Samples without a valid measurement since the last one: after a gap the filter starts
    /// again from the next measurement (its rate and level are stale; bridging them sent
    /// the one-step error after a 0.2 s sensor dropout to 1e-2).
    #[serde(default)]
    pub missed: u32,
}

impl Trend {
    /// Whether the state is one the filter can be in (finite rate, positive finite noise
    /// variance and process noise, non-negative innovation mean square): checked on a state
    /// restored from a snapshot.
    pub fn is_valid(&self) -> bool {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        self.rate.is_finite()
            && pos(self.noise_var)
            && pos(self.accel)
            && self.nu_prev.is_finite()
            && self.nu_ms.is_finite()
            && self.nu_ms >= 0.0
    }

    /// A filter that has seen nothing yet.
    pub fn new(settings: &CorrectionSettings) -> Self {
        Self {
            level: f64::NAN,
            rate: 0.0,
            noise_var: settings.noise_var0,
            accel: settings.accel,
            nu_prev: 0.0,
            nu_ms: 0.0,
            model: f64::NAN,
            y1: f64::NAN,
            y2: f64::NAN,
            missed: 0,
        }
    }

    /// The one-step prediction of the strain at a sample whose model output (before any
    /// update at that sample) is `model_prior`; NaN before the first sample.
    pub fn predict(&self, settings: &CorrectionSettings, model_prior: f64) -> f64 {
        let d = model_prior - self.model;
        if self.missed > 0 {
            // Across a gap the model's own motion, not the stale rate.
            return self.level + if d.is_finite() { d } else { 0.0 };
        }
        let w = settings.gate * (self.rate.abs() + self.noise_var.sqrt());
        // Not f64::clamp, which panics on a NaN bound (a state restored from outside).
        let d = if !d.is_finite() {
            0.0
        } else if d > w {
            w
        } else if d < -w {
            -w
        } else {
            d
        };
        self.level + self.rate + settings.increment_gain * d
    }

    /// The measurement `y` at the sample predicted by [`Self::predict`] with `model_prior`;
    /// `model_post` is the model's output after its own update at the temperature the next
    /// step starts from (after any correction of the estimate: a correction is not motion,
    /// and the next increment is taken from there). A non-finite input changes nothing.
    pub fn update(
        &mut self,
        settings: &CorrectionSettings,
        model_prior: f64,
        model_post: f64,
        y: f64,
    ) {
        if !(y.is_finite() && model_post.is_finite()) {
            self.miss();
            return;
        }
        if !self.level.is_finite() || self.missed > 0 {
            self.level = y;
            self.rate = 0.0;
            self.nu_prev = 0.0;
            self.model = model_post;
            self.y1 = y;
            self.y2 = f64::NAN;
            self.missed = 0;
            return;
        }
        let y_hat = self.predict(settings, model_prior);
        let nu = y - y_hat;
        if !nu.is_finite() {
            return;
        }
        if self.y2.is_finite() {
            let dd = y - 2.0 * self.y1 + self.y2;
            let v = self.noise_var + (dd * dd / 6.0 - self.noise_var) / settings.noise_samples;
            if v.is_finite() {
                self.noise_var = v.max(f64::MIN_POSITIVE);
            }
        }
        let ms = self.nu_ms + (nu * nu - self.nu_ms) / WHITENESS_SAMPLES;
        if ms.is_finite() && ms > 0.0 {
            self.nu_ms = ms;
            let step = settings.adapt_rate * nu * self.nu_prev / ms;
            let (lo, hi) = (settings.accel / 100.0, settings.accel * 100.0);
            let a = (self.accel.ln() + step).exp().clamp(lo, hi);
            if a.is_finite() {
                self.accel = a;
            }
        }
        self.nu_prev = nu;
        let (alpha, beta) = kalata_gains(self.accel / self.noise_var.sqrt());
        self.level = y_hat + alpha * nu;
        self.rate += beta * nu;
        self.model = model_post;
        self.y2 = self.y1;
        self.y1 = y;
    }

    /// A sample without a valid measurement: the filter starts again from the next one
    /// (see `missed`).
    pub fn miss(&mut self) {
        if self.level.is_finite() {
            self.missed = self.missed.saturating_add(1);
        }
    }

    /// Where the model's increments start from, `y_f + g s` (`g` the increment gain; NaN
    /// before the first sample): the output correction is this minus the model's output at
    /// the temperature the prediction starts from, so the MPC's `NPM(T(k+j)) + bias` is the
    /// filtered strain carried by the model's increments (and by the rate beyond them when
    /// `g = 1`; with `g = 0` the rate is the whole strain's, which the increments already
    /// carry).
    pub fn base(&self, settings: &CorrectionSettings) -> f64 {
        self.level + settings.increment_gain * self.rate
    }
}

/// The lost-model test's running statistics (see [`CorrectionSettings::lost_window`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LostTest {
    /// Running mean square one-step error of the adapted model.
    pub ms_adapted: f64,
    /// The same of the open-loop model at the same samples.
    pub ms_open_loop: f64,
    /// Valid samples since the start or the last reset.
    pub samples: u64,
}

impl LostTest {
    /// Adds one sample's one-step errors; true when the adapted model is found lost (the
    /// statistics then restart).
    pub fn add(
        &mut self,
        settings: &CorrectionSettings,
        err_adapted: f64,
        err_open_loop: f64,
        noise_var: f64,
    ) -> bool {
        let w = settings.lost_window;
        if w == 0 || !(err_adapted.is_finite() && err_open_loop.is_finite()) {
            return false;
        }
        let a = 1.0 / f64::from(w);
        self.ms_adapted += a * (err_adapted * err_adapted - self.ms_adapted);
        self.ms_open_loop += a * (err_open_loop * err_open_loop - self.ms_open_loop);
        self.samples += 1;
        let v = if noise_var.is_finite() {
            noise_var.max(0.0)
        } else {
            0.0
        };
        if self.samples >= u64::from(w) && self.ratio(v) > settings.lost_ratio {
            *self = Self::default();
            return true;
        }
        false
    }

    /// `(ms_adapted + v) / (ms_open_loop + v)`, the test's statistic.
    pub fn ratio(&self, noise_var: f64) -> f64 {
        (self.ms_adapted + noise_var) / (self.ms_open_loop + noise_var).max(f64::MIN_POSITIVE)
    }
}
