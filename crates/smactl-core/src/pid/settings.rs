//! The PID settings, their validation and defaults, and the tuning rule from a step response.

use super::*;

/// Settings of the PID baseline. JSON form: every field, unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidSettings {
    /// Proportional gain Kc, A per unit strain (negative for a wire that contracts when hot).
    pub kp: f64,
    /// Integral time Ti, s (> 0; `f64::INFINITY` is not accepted, use a large value).
    pub ti: f64,
    /// Derivative time Td, s (>= 0; 0 is a PI controller).
    pub td: f64,
    /// Derivative filter: `tf = td / n_filter` (> 0; 10 is the usual choice).
    pub n_filter: f64,
    /// Back-calculation tracking time Tt, s (> 0; `sqrt(Ti Td)`, or Ti for a PI, is usual).
    pub tt: f64,
    /// Sample time, s.
    pub ts: f64,
    /// Lower current bound, A.
    pub u_min: f64,
    /// Upper current bound, A.
    pub u_max: f64,
}

/// The gains a running PID can be given (`smactl pid`): the settings' own terms, each left as
/// it is when `None`. The period and the current bounds are the controller's, not the PID's, so
/// they are not here. JSON form: any subset of the keys; unknown keys are errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain Kc, A per unit strain.
    #[serde(default)]
    pub kp: Option<f64>,
    /// Integral time Ti, s.
    #[serde(default)]
    pub ti: Option<f64>,
    /// Derivative time Td, s.
    #[serde(default)]
    pub td: Option<f64>,
    /// Derivative filter ratio (`tf = td / n_filter`).
    #[serde(default)]
    pub n_filter: Option<f64>,
    /// Back-calculation tracking time Tt, s.
    #[serde(default)]
    pub tt: Option<f64>,
}

impl PidGains {
    /// Parses the JSON object form; the error names an unknown key or a value of the wrong type.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        serde_json::from_str(text).map_err(|e| Error::InvalidInput(format!("pid gains: {e}")))
    }
}

impl PidSettings {
    /// These settings with `gains` in place of their own terms, validated: the error names the
    /// field and the value (`pid.ti must be finite and > 0, got -1`), and nothing changes.
    pub fn with_gains(&self, gains: &PidGains) -> Result<Self, Error> {
        let s = Self {
            kp: gains.kp.unwrap_or(self.kp),
            ti: gains.ti.unwrap_or(self.ti),
            td: gains.td.unwrap_or(self.td),
            n_filter: gains.n_filter.unwrap_or(self.n_filter),
            tt: gains.tt.unwrap_or(self.tt),
            ..*self
        };
        s.validate()?;
        Ok(s)
    }

    /// IMC-PID for a first-order plus dead time plant (see the module docs):
    /// `theta_e = dead_time + ts / 2`, `tau_c = max(theta_e, ts)`,
    /// `Kc = (tau + theta_e / 2) / (gain (tau_c + theta_e / 2))`, `Ti = tau + theta_e / 2`,
    /// `Td = tau theta_e / (2 tau + theta_e)`, `n_filter = 10`, `Tt = sqrt(Ti Td)`.
    pub fn from_step_response(
        gain: f64,
        tau: f64,
        dead_time: f64,
        ts: f64,
        u_min: f64,
        u_max: f64,
    ) -> Result<Self, Error> {
        if !(gain.is_finite() && gain != 0.0) {
            return Err(Error::InvalidInput(format!(
                "pid tuning: gain must be finite and non-zero, got {gain}"
            )));
        }
        if !(tau.is_finite() && tau > 0.0 && dead_time.is_finite() && dead_time >= 0.0) {
            return Err(Error::InvalidInput(format!(
                "pid tuning: tau > 0 and dead_time >= 0 required, got tau = {tau}, dead_time = {dead_time}"
            )));
        }
        let theta = dead_time + 0.5 * ts;
        let tau_c = theta.max(ts);
        let ti = tau + 0.5 * theta;
        let td = tau * theta / (2.0 * tau + theta);
        let s = Self {
            kp: ti / (gain * (tau_c + 0.5 * theta)),
            ti,
            td,
            n_filter: 10.0,
            tt: (ti * td).sqrt().max(ts),
            ts,
            u_min,
            u_max,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks every field; the error names the field and the value.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |m: String| Err(Error::InvalidInput(format!("pid.{m}")));
        if !self.kp.is_finite() {
            return bad(format!("kp must be finite, got {}", self.kp));
        }
        let positive = [
            ("ti", self.ti),
            ("n_filter", self.n_filter),
            ("tt", self.tt),
            ("ts", self.ts),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.td.is_finite() && self.td >= 0.0) {
            return bad(format!("td must be finite and >= 0, got {}", self.td));
        }
        crate::error::current_bounds("pid", self.u_min, self.u_max)
    }

    /// Parses the JSON object form; the error gives the path of the offending key.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        crate::error::settings_from_json("pid settings", text, Self::validate)
    }
}

impl Default for PidSettings {
    /// [`PidSettings::from_step_response`] applied to [`fit_fopdt`] of the synthetic wire's
    /// response to a 0.37 -> 0.39 A step in the middle of its heating transformation (test
    /// `pid::tests::defaults_are_the_tuning_rule` re-derives these): gain -0.8106 strain/A,
    /// tau 5.306 s, dead time 0.1377 s, Ts 30 ms, u in [0.15, 0.5] A.
    fn default() -> Self {
        Self {
            kp: -28.99,
            ti: 5.383,
            td: 0.07529,
            n_filter: 10.0,
            tt: 0.63658,
            ts: 0.03,
            u_min: 0.15,
            u_max: 0.5,
        }
    }
}
