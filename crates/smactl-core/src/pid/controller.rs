//! The PID controller with anti-windup: state, step and bumpless transfer.

use super::*;

/// Why a PID step returned what it did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PidStatus {
    /// The output is within the bounds.
    Ok,
    /// The output was clamped to a bound (back-calculation is unwinding the integrator).
    Saturated,
    /// A non-finite input; the output is `u_min` and the state is unchanged.
    InvalidInput,
}

/// The result of one PID step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidOutput {
    /// The current to apply, within `[u_min, u_max]`.
    pub u: f64,
    /// The output before the clamp (NaN on invalid input).
    pub unclamped: f64,
    /// What happened.
    pub status: PidStatus,
}

/// The PID controller: settings and state (integrator, filtered derivative, last measurement).
/// `Copy` and serialisable, so it can be snapshotted and restored bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pid {
    settings: PidSettings,
    /// Integral term, A.
    integral: f64,
    /// Filtered derivative term, A.
    derivative: f64,
    /// Last measurement (None before the first step: no derivative then).
    y_prev: Option<f64>,
}

impl Pid {
    /// A controller with validated settings and zero state.
    pub fn new(settings: PidSettings) -> Result<Self, Error> {
        settings.validate()?;
        Ok(Self {
            settings,
            integral: 0.0,
            derivative: 0.0,
            y_prev: None,
        })
    }

    /// The settings.
    #[inline]
    pub fn settings(&self) -> &PidSettings {
        &self.settings
    }

    /// The integral term, A.
    #[inline]
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Clears the state (integrator, derivative, last measurement).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.derivative = 0.0;
        self.y_prev = None;
    }

    /// Bumpless switch-in: sets the integrator so that a step with this `setpoint`, measurement
    /// `y` and feedforward `ff` outputs `u_now` (clipped to the bounds), and clears the
    /// derivative. Non-finite inputs reset the state instead (and return false).
    pub fn bumpless(&mut self, u_now: f64, setpoint: f64, y: f64, ff: f64) -> bool {
        if !(u_now.is_finite() && setpoint.is_finite() && y.is_finite() && ff.is_finite()) {
            self.reset();
            return false;
        }
        let s = &self.settings;
        let u = u_now.clamp(s.u_min, s.u_max);
        self.integral = u - ff - s.kp * (setpoint - y);
        self.derivative = 0.0;
        self.y_prev = Some(y);
        true
    }

    /// New settings (gains) while running, bumplessly: the integrator is set as by
    /// [`Pid::bumpless`] for `u_now`, `setpoint` and `y`, so the next step with them outputs
    /// `u_now` and goes on with the new gains from there. Invalid settings are refused and
    /// change nothing; non-finite `u_now`, `setpoint` or `y` (nothing applied yet) leave the
    /// state reset.
    pub fn retune(
        &mut self,
        settings: PidSettings,
        u_now: f64,
        setpoint: f64,
        y: f64,
    ) -> Result<(), Error> {
        settings.validate()?;
        self.settings = settings;
        self.bumpless(u_now, setpoint, y, 0.0);
        Ok(())
    }

    /// One sample: measurement `y`, `setpoint`, feedforward current `ff` (0 when unused).
    pub fn step(&mut self, setpoint: f64, y: f64, ff: f64) -> PidOutput {
        let s = self.settings;
        if !(setpoint.is_finite() && y.is_finite() && ff.is_finite()) {
            return PidOutput {
                u: s.u_min,
                unclamped: f64::NAN,
                status: PidStatus::InvalidInput,
            };
        }
        let e = setpoint - y;
        let p = s.kp * e;
        let tf = s.td / s.n_filter;
        self.derivative = match self.y_prev {
            Some(yp) => (tf * self.derivative - s.kp * s.td * (y - yp)) / (tf + s.ts),
            None => 0.0,
        };
        let v = p + self.integral + self.derivative + ff;
        let u = v.clamp(s.u_min, s.u_max);
        let next = self.integral + s.kp * s.ts / s.ti * e + s.ts / s.tt * (u - v);
        // Guard against an overflow poisoning the state (huge gains); the output stays clamped.
        if next.is_finite() && self.derivative.is_finite() {
            self.integral = next;
        } else {
            self.integral = 0.0;
            self.derivative = 0.0;
        }
        self.y_prev = Some(y);
        // An overflowed (NaN) output is treated as saturated low: the safe side.
        let within = v >= s.u_min && v <= s.u_max;
        PidOutput {
            u: if u.is_finite() { u } else { s.u_min },
            unclamped: v,
            status: if within {
                PidStatus::Ok
            } else {
                PidStatus::Saturated
            },
        }
    }
}
