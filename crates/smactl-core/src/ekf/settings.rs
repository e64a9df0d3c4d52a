//! The settings of the iterated EKF and its guards, and the metric of its noise.

use crate::error::Error;
use serde::{Deserialize, Serialize};

/// Most iterations per sample accepted by [`EkfSettings::validate`].
pub const MAX_ITERATIONS: u32 = 16;

/// Most temperatures of the curve-deviation guard accepted by [`EkfSettings::validate`]: each
/// is two network evaluations in every update (the defaults use 12).
pub const MAX_CURVE_DEV_POINTS: u32 = 256;

/// The per-weight metric `S` (diagonal) of the process noise, the initial covariance and the cap.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scaling {
    /// `S = I`: `q`, `p0` and `p_max` are variances of the weights themselves, as in (2.36).
    Identity,
    /// `S_jj = 1 / mean_T (df/dw_j)^2` over [`SCALE_POINTS`] temperatures spanning the table's
    /// levels, at the offline weights of each curve (floored at [`SCALE_FLOOR`]): a weight's
    /// variance `p0 S_jj` moves its curve by about `sqrt(p0)` strain RMS, whatever the weight's
    /// units (an input bias near -20 and an output weight near 0.01 get comparable effect).
    /// `q`, `p0` and `p_max` are then strain^2.
    Output,
}

/// Temperatures of the [`Scaling::Output`] average.
pub const SCALE_POINTS: usize = 33;

/// Smallest mean squared sensitivity of [`Scaling::Output`] (so `S_jj <= 1 / SCALE_FLOOR`).
pub const SCALE_FLOOR: f64 = 1e-8;

/// How much more wrong-way (strain) an update may leave than it found before the direction
/// guard counts it ([`EkfSettings::max_wrong_way`]): rounding. An update that changes nothing
/// (a zero innovation) leaves the same wrongness up to a few 1e-19, and with the guard at 0 that
/// rounding decided; 1e-12 per update would take a million updates to bend a branch by 1e-6.
pub const WRONG_WAY_ROUNDING: f64 = 1e-12;

/// Settings of the iterated EKF and its guards. Missing keys take the [`Default`] values;
/// unknown keys are errors. Units: strain is a fraction, temperature Celsius, weights in the
/// layout of [`crate::mlp`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfSettings {
    /// Process noise `q` of (2.23)/(2.26): `Q = q S` (`S = I_14` in the thesis, see
    /// [`Self::scaling`]), added to the covariance of the weights of the curves in use, per
    /// update.
    pub q: f64,
    /// Measurement noise variance `R` of (2.24)/(2.27), strain^2.
    pub r: f64,
    /// Iterations `n` of (2.27)-(2.30) per sample, 1 to [`MAX_ITERATIONS`].
    pub iterations: u32,
    /// Initial covariance of every curve's weights: `P = p0 S` per curve (`S` of
    /// [`Self::scaling`]).
    pub p0: f64,
    /// Cap on each diagonal element of `P`, `P_jj <= p_max S_jj`; a larger variance is scaled
    /// down by a congruence `D P D` (which keeps `P` symmetric positive semi-definite). Bounds
    /// the random walk of the weights the data cannot see.
    pub p_max: f64,
    /// The metric `S` of `Q = q S`, `P0 = p0 S` and the cap: identity (the thesis), or
    /// per-weight output scaling (see [`Scaling`]).
    pub scaling: Scaling,
    /// Fraction `rho` in `[0, 1)` of the way back to the offline weights per update, before the
    /// measurement: `W^1 = W_off + (1 - rho) (W - W_off)`, `P^1 = (1 - rho)^2 P + Q` (a
    /// mean-reverting process model instead of the random walk (2.23); 0 is the thesis).
    pub pull: f64,
    /// An innovation `|y - y_p|` above this (strain) is not a measurement of this wire: rejected.
    pub max_innovation: f64,
    /// Largest change of any one weight in one update, `|dW_j| <= max_weight_step sqrt(S_jj)`
    /// (so in strain with [`Scaling::Output`]); a larger step is rejected.
    pub max_weight_step: f64,
    /// Largest magnitude of any adapted weight; beyond it the update is rejected.
    pub max_weight_abs: f64,
    /// An update whose post-fit error `|y - y_p(W(k))|` exceeds
    /// `max_post_ratio * |y - y_p(W^1)| + post_slack` made things worse (the linearisation
    /// failed): rejected. `W^1` is the prior, pulled if [`Self::pull`] is set.
    pub max_post_ratio: f64,
    /// Absolute slack (strain) of the post-fit test, so updates at the noise floor pass.
    pub post_slack: f64,
    /// If set, an adapted curve may differ from its offline curve by at most this (strain) at
    /// every one of [`Self::curve_dev_points`] temperatures spread over its table's levels, and
    /// at the two temperatures the update fits through (the sample's and the branch's anchor
    /// `T_mem` of (2.20)); an update that would bend it further is rejected. Without the last
    /// two, a narrow bump between grid points passes: the update can move `f(T_mem)`, which
    /// shifts the whole branch, and a later reversal near `T_mem` inherits the bump.
    pub max_curve_dev: Option<f64>,
    /// Number of temperatures (>= 2) for the curve-deviation test.
    pub curve_dev_points: u32,
    /// If set, an update that turns the active branch the wrong way between its anchor
    /// `T_mem` and the sample by more than this (strain), and further than the prior did, is
    /// rejected. Every branch of a wire moves the way its major loop does
    /// ([`Npm::major_direction`]); where the wire sits in a dead band and the estimate is off,
    /// the anchor pins the branch and the only way to fit the offset is a slope of the wrong
    /// sign, which the predictive controller then follows (it held a wire that had to cool at
    /// the current of its target for 10 s, seen on a simulated wire). The output correction
    /// takes offsets instead. Missing in JSON: none.
    pub max_wrong_way: Option<f64>,
    /// Length, in accepted updates, of the running mean squares the divergence test compares.
    pub divergence_window: u32,
    /// Divergence: the adapted model's running RMS one-step error exceeds this many times the
    /// offline curves' on the same branch...
    pub divergence_ratio: f64,
    /// ...and exceeds this absolute level (strain), so two tiny errors never trip it.
    pub divergence_floor: f64,
    /// Divergence: this many rejected updates in a row.
    pub max_consecutive_rejections: u32,
}

impl Default for EkfSettings {
    /// Settings for *prediction* in SI units (strain a fraction, camera noise 4e-4 RMS), chosen
    /// by measurement (`cargo test -p smactl-core --release ekf::tests::tuning -- --ignored
    /// --nocapture`, candidates from `EKF_TUNE`, `EKF_TUNE_DISTURBED=1`): a synthetic wire whose true curves are
    /// the offline ones shifted 4 C, scaled 10 % and perturbed 2 % per weight, 20 000 noisy
    /// samples of random ramps at 5-20 mA/s-like rates, three seeds; RMS strain against the
    /// noise-free truth (`static`; `disturbed`: the truth changes again halfway, scores on the
    /// second half):
    ///
    /// | settings | 1 step | 3 ahead | 100 ahead (3 s) | fresh run, open loop |
    /// | --- | --- | --- | --- | --- |
    /// | offline NPM (static / disturbed) | 6.1e-3 / 1.0e-2 | same | same | 5.9e-3 / 4.5e-3 |
    /// | thesis (2.36), static | 3.3e-4 | 4.0e-4 | 6.2e-3 | 2.2e-2 |
    /// | default, static | 1.4e-4 | 1.4e-4 | 1.0e-3 | 9.0e-4 |
    /// | thesis, disturbed | 3.2e-4 | 3.6e-4 | 5.5e-3 | 2.6e-2 |
    /// | default, disturbed | 2.2e-4 | 2.4e-4 | 1.9e-3 | 8.4e-3 |
    ///
    /// The thesis's `Q = 0.1 I`, `R = 0.05` (gain near 1) fits each sample and bends the curves
    /// by up to 0.06 strain, so 3 s ahead it is no better than the offline model and a fresh
    /// run is 4x worse. Adaptation is local (a curve learns where it is used), so after a
    /// disturbance a fresh open-loop run is worse than the offline model for both (8.4e-3 vs
    /// 4.5e-3); what the controller uses, the next seconds, is 5x (3 s) to 40x (3 samples)
    /// better. What makes the
    /// difference, in order: `R` = the noise variance (1.6e-7); [`Scaling::Output`]
    /// (with `S = I` the input weights, whose sensitivities differ by 100x, move in badly
    /// conditioned directions: 2.0e-4 / 2.1e-4 / 1.4e-3 / 1.1e-3 static, 6.8e-4 one step
    /// disturbed); `p0` = 1e-6 strain^2 per weight (1e-5: 1.5e-3 one step, updates
    /// rejected); `q` = 1e-10 per sample (0 stops adapting: 1.7e-3 one step after the
    /// disturbance; 1e-8 bends: 8.3e-3 fresh run static); n = 2 (n = 1: 2.8e-4 one step
    /// disturbed). The pull and the cap did not change these numbers: the cap (`p_max` =
    /// 1e-5, ten times `p0`) bounds the random walk of unseen weights over hours; the curve
    /// band (0.03 strain, three quarters of the synthetic wire's span; 0.02 rejected
    /// legitimate updates) never binds with these settings and rejects runaway bending.
    fn default() -> Self {
        Self {
            q: 1e-10,
            r: 1.6e-7,
            iterations: 2,
            p0: 1e-6,
            p_max: 1e-5,
            scaling: Scaling::Output,
            pull: 0.0,
            max_innovation: 0.05,
            max_weight_step: 0.05,
            max_weight_abs: 1e4,
            max_post_ratio: 1.5,
            post_slack: 1e-6,
            max_curve_dev: Some(0.03),
            curve_dev_points: 12,
            max_wrong_way: None,
            divergence_window: 200,
            divergence_ratio: 2.0,
            divergence_floor: 1e-3,
            max_consecutive_rejections: 50,
        }
    }
}

impl EkfSettings {
    /// The thesis's settings (2.36): `Q = 0.1 I_14`, `R = 0.05`, `n = 2`, with `P0 = Q` and
    /// only the guards against non-finite or impossible values (no pull, no curve band).
    pub fn thesis() -> Self {
        Self {
            q: 0.1,
            r: 0.05,
            iterations: 2,
            p0: 0.1,
            p_max: 1e3,
            scaling: Scaling::Identity,
            pull: 0.0,
            max_innovation: 0.5,
            max_weight_step: 1e3,
            max_weight_abs: 1e6,
            max_post_ratio: 10.0,
            post_slack: 1e-6,
            max_curve_dev: None,
            curve_dev_points: 12,
            max_wrong_way: None,
            divergence_window: 200,
            divergence_ratio: 10.0,
            divergence_floor: 1e-2,
            max_consecutive_rejections: 50,
        }
    }

    /// Checks every field's domain; the error names the field and the value.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |name: &str, v: &dyn std::fmt::Display, want: &str| {
            Err(Error::InvalidInput(format!(
                "ekf.{name} must be {want}, got {v}"
            )))
        };
        let pos = [
            ("r", self.r),
            ("p0", self.p0),
            ("max_innovation", self.max_innovation),
            ("max_weight_step", self.max_weight_step),
            ("max_weight_abs", self.max_weight_abs),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, &v, "finite and > 0");
            }
        }
        let nonneg = [
            ("q", self.q),
            ("post_slack", self.post_slack),
            ("divergence_floor", self.divergence_floor),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, &v, "finite and >= 0");
            }
        }
        if !(self.p_max.is_finite() && self.p_max >= self.p0) {
            return bad("p_max", &self.p_max, "finite and >= p0");
        }
        if !(self.pull.is_finite() && (0.0..1.0).contains(&self.pull)) {
            return bad("pull", &self.pull, "in [0, 1)");
        }
        for (name, v) in [
            ("max_post_ratio", self.max_post_ratio),
            ("divergence_ratio", self.divergence_ratio),
        ] {
            if !(v.is_finite() && v >= 1.0) {
                return bad(name, &v, "finite and >= 1");
            }
        }
        if let Some(d) = self.max_curve_dev {
            if !(d.is_finite() && d > 0.0) {
                return bad("max_curve_dev", &d, "finite and > 0, or null");
            }
        }
        if let Some(d) = self.max_wrong_way {
            if !(d.is_finite() && d >= 0.0) {
                return bad("max_wrong_way", &d, "finite and >= 0, or null");
            }
        }
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            return bad(
                "iterations",
                &self.iterations,
                &format!("in 1..={MAX_ITERATIONS}"),
            );
        }
        if !(2..=MAX_CURVE_DEV_POINTS).contains(&self.curve_dev_points) {
            return bad(
                "curve_dev_points",
                &self.curve_dev_points,
                &format!("in 2..={MAX_CURVE_DEV_POINTS}"),
            );
        }
        if self.divergence_window < 1 {
            return bad("divergence_window", &self.divergence_window, ">= 1");
        }
        if self.max_consecutive_rejections < 1 {
            return bad(
                "max_consecutive_rejections",
                &self.max_consecutive_rejections,
                ">= 1",
            );
        }
        Ok(())
    }
}
