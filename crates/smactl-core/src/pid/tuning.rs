//! The first-order-plus-dead-time fit of a step response, behind the tuning rule.

use super::*;

/// A first-order plus dead time model `K exp(-theta s) / (tau s + 1)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fopdt {
    /// Static gain K, output units per input unit.
    pub gain: f64,
    /// Time constant tau, s.
    pub tau: f64,
    /// Dead time theta, s.
    pub dead_time: f64,
}

/// Fits a first-order plus dead time model to a step response: `y` sampled every `ts` seconds,
/// `y[0]` the value before the step, the step of size `du` applied at sample 0, `y` long enough
/// to have settled (its last value is taken as the final value). Two-point method: with `t28`
/// and `t63` the times the response first covers 28.3 % and 63.2 % of its change,
/// `tau = 1.5 (t63 - t28)` and `theta = t63 - tau` (floored at 0); times are interpolated
/// between samples.
pub fn fit_fopdt(ts: f64, y: &[f64], du: f64) -> Result<Fopdt, Error> {
    if !(ts.is_finite() && ts > 0.0 && du.is_finite() && du != 0.0) {
        return Err(Error::InvalidInput(format!(
            "fit_fopdt: ts must be > 0 and du finite and non-zero, got ts = {ts}, du = {du}"
        )));
    }
    if y.len() < 3 || y.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidInput(format!(
            "fit_fopdt: needs at least 3 finite samples, got {}",
            y.len()
        )));
    }
    let (y0, y1) = (y[0], y[y.len() - 1]);
    let dy = y1 - y0;
    if dy == 0.0 {
        return Err(Error::Numerical(
            "fit_fopdt: the response did not change".into(),
        ));
    }
    // Finite samples and step can still overflow: y from -MAX to MAX, or a step of 1e-308.
    if !(dy.is_finite() && (dy / du).is_finite()) {
        return Err(Error::Numerical(format!(
            "fit_fopdt: the gain {dy} / {du} is not a finite number"
        )));
    }
    let crossing = |frac: f64| -> Option<f64> {
        let level = frac;
        let mut prev = 0.0;
        for (k, v) in y.iter().enumerate() {
            let p = (v - y0) / dy;
            if p >= level {
                if k == 0 {
                    return Some(0.0);
                }
                let f = (level - prev) / (p - prev);
                return Some(ts * ((k - 1) as f64 + f));
            }
            prev = p;
        }
        None
    };
    let (Some(t28), Some(t63)) = (crossing(0.283), crossing(0.632)) else {
        return Err(Error::Numerical(
            "fit_fopdt: the response never reached 63 % of its change".into(),
        ));
    };
    let tau = 1.5 * (t63 - t28);
    if tau <= 0.0 {
        return Err(Error::Numerical(format!(
            "fit_fopdt: non-positive time constant (t28 = {t28}, t63 = {t63})"
        )));
    }
    let fit = Fopdt {
        gain: dy / du,
        tau,
        dead_time: (t63 - tau).max(0.0),
    };
    // A period near f64::MAX overflows the times the same way.
    if !(fit.tau.is_finite() && fit.dead_time.is_finite()) {
        return Err(Error::Numerical(format!(
            "fit_fopdt: the fit is not finite: {fit:?}"
        )));
    }
    Ok(fit)
}
