//! The optimisation problem: the inputs a solve starts from, the prediction over the horizon
//! (2.38)-(2.39) with its Jacobian by forward-mode chain rule, and the residuals and cost (2.37)
//! it feeds to a [`Sink`].

use super::jacobian::{anchor_terms, monotone_envelope, monotone_start, same, Anchors};
use super::{Mpc, UVec, NU_MAX};
use crate::preisach::{Memory, Npm};
use crate::thermal::ThermalParams;
use nalgebra::SMatrix;

/// The state the prediction starts from, and the setpoints.
#[derive(Clone, Copy, Debug)]
pub struct MpcInput<'a> {
    /// Temperature estimate T(k), C.
    pub t: f64,
    /// The NPM memory at k (after the model was stepped to T(k)); the solver copies it.
    pub memory: &'a Memory,
    /// The current applied during the previous sample, u(k-1), A.
    pub u_prev: f64,
    /// Wire resistance R for the prediction, ohms.
    pub r: f64,
    /// Output correction added to every prediction (measured minus modelled strain).
    pub bias: f64,
    /// Setpoints from now on: `setpoints[j]` is the target of `y_p(k+j)`, the last entry
    /// holds beyond the slice. `[yd]` is the thesis's constant `yd(k)`.
    pub setpoints: &'a [f64],
    /// The temperature the previous solve aimed at for the same held setpoint, C (NaN:
    /// none). With [`MpcSettings::hold_band`], a held setpoint the model still meets there
    /// keeps it as the target (see [`Mpc::feedforward`]).
    pub t_hold: f64,
}

/// The (damped) normal-equation matrix.
pub(super) type UMat = SMatrix<f64, NU_MAX, NU_MAX>;

/// Receives each residual of the prediction and its row of `Je = de/dU`.
pub(super) trait Sink {
    fn add(&mut self, r: f64, row: &UVec);
}

/// Accumulates the cost and the normal equations `Je'Je`, `Je'e` on the fly.
pub(super) struct Normal {
    pub(super) cost: f64,
    pub(super) a: UMat,
    pub(super) g: UVec,
}

impl Normal {
    pub(super) fn new() -> Self {
        Self {
            cost: 0.0,
            a: UMat::zeros(),
            g: UVec::zeros(),
        }
    }
}

impl Sink for Normal {
    #[inline]
    fn add(&mut self, r: f64, row: &UVec) {
        self.cost += r * r;
        self.a.ger(1.0, row, row, 1.0);
        self.g.axpy(r, row, 1.0);
    }
}

/// Accumulates the cost only.
pub(super) struct CostOnly(pub(super) f64);

impl Sink for CostOnly {
    #[inline]
    fn add(&mut self, r: f64, _row: &UVec) {
        self.0 += r * r;
    }
}

/// Writes residuals and rows into a caller slice (for tests and the reference comparison).
struct Rows<'a> {
    out: &'a mut [(f64, UVec)],
    n: usize,
}

impl Sink for Rows<'_> {
    fn add(&mut self, r: f64, row: &UVec) {
        if let Some(slot) = self.out.get_mut(self.n) {
            *slot = (r, *row);
        }
        self.n += 1;
    }
}

impl Mpc {
    /// Number of residuals of one prediction: the costed samples, the moves, the terminal term.
    pub fn n_residuals(&self) -> usize {
        let s = &self.settings;
        s.n2 - s.n1 + 1 + s.nu + usize::from(s.terminal_weight > 0.0)
    }

    /// The index of the free move that acts during predicted sample `j` (u(k+j)).
    #[inline]
    pub(super) fn move_index(&self, j: usize) -> usize {
        (j / self.settings.block).min(self.settings.nu - 1)
    }

    /// Setpoint for `y_p(k+j)`.
    #[inline]
    pub(super) fn setpoint(sp: &[f64], j: usize) -> f64 {
        sp[j.min(sp.len() - 1)]
    }

    /// Whether the setpoint is held over the horizon (the same value up to `y_d(k+N2)`): only
    /// then does the hold band apply, since a moving reference reverses on purpose.
    #[inline]
    pub(crate) fn held(sp: &[f64], n2: usize) -> bool {
        sp[..sp.len().min(n2 + 1)].iter().all(|v| *v == sp[0])
    }

    /// Runs the prediction for control vector `u` and feeds each residual and its Jacobian row
    /// to `sink`. Forward-mode chain rule: `dT(k+j+1)/dU = a dT(k+j)/dU + b e_i` with
    /// `(a, b)` from [`ThermalParams::step_partials`], `dy/dU = (dy/dT) dT/dU`.
    fn predict<S: Sink>(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        (t_target, dir, span): (f64, f64, f64),
        sink: &mut S,
    ) {
        let s = &self.settings;
        let mut mem = *x.memory;
        let mut t = x.t;
        let mut dt = UVec::zeros();
        let inv_y = 1.0 / s.y_scale;
        // The running extremum and, once the prediction has moved it, its derivatives.
        let mut peak = mem.peak();
        let mut dpeak: Option<(UVec, UVec)> = None;
        let mut anchors = Anchors::new();
        // The monotone envelope: the last costed (y, dy/dU) and the sign of the temperature
        // step that produced it.
        let mut env = monotone_start(npm, &mem, t, dir);
        // The model's output at the present temperature, for the latent heat's secant.
        let mut y_prev = if span != 0.0 {
            npm.step(&mut { mem }, t)
        } else {
            f64::NAN
        };
        for j in 1..=s.n2 {
            let i = self.move_index(j - 1);
            let (next, a, b) = th.step_partials(t, u[i], x.r, s.ts);
            // Latent heat: the step shrinks by the factor f, held constant in the Jacobian.
            let f = if span != 0.0 {
                let dy = npm.step(&mut { mem }, next) - y_prev;
                th.latent_factor(next - t, dy, span)
            } else {
                1.0
            };
            let (next, a, b) = (t + (next - t) * f, 1.0 + (a - 1.0) * f, b * f);
            dt *= a;
            dt[i] += b;
            // The sign of the temperature step (0 when it did not move).
            let moved = f64::from(i8::from(next > t) - i8::from(next < t));
            t = next;
            let (y, slope) = npm.step_slope(&mut mem, t);
            y_prev = y;
            let top = mem.extrema().last().copied();
            // A reversal stores the previous running extremum: it keeps its derivatives.
            if let (Some(e), Some((dtp, dyp))) = (top, dpeak) {
                if same(&e, &peak) {
                    anchors.insert(&e, &dtp, &dyp);
                }
            }
            let mut dy = dt * slope;
            if let Some(e) = top {
                if let Some((dtm, dym)) = anchors.get(&e) {
                    dy += anchor_terms(npm, &mem, t, &e, &dtm, &dym);
                }
            }
            let p = mem.peak();
            if p.t.to_bits() == t.to_bits() && p.y.to_bits() == y.to_bits() {
                dpeak = Some((dt, dy));
            }
            peak = p;
            let (y, dy) = monotone_envelope(&mut env, y, dy, moved, dir);
            if j >= s.n1 {
                let yd = Self::setpoint(x.setpoints, j);
                let r = (yd - (y + x.bias)) * inv_y;
                sink.add(r, &(dy * -inv_y));
            }
        }
        let w = s.lambda / s.u_scale;
        for i in 0..s.nu {
            let prev = if i == 0 { x.u_prev } else { u[i - 1] };
            let mut row = UVec::zeros();
            row[i] = w;
            if i > 0 {
                row[i - 1] = -w;
            }
            sink.add(w * (u[i] - prev), &row);
        }
        if s.terminal_weight > 0.0 {
            let wt = s.terminal_weight;
            sink.add(wt * (t_target - t), &(dt * -wt));
        }
    }

    /// The prediction alone, for given currents: `out[j - 1] = y_p(k+j)` (bias included) for
    /// `j = 1..=out.len()`, the current `currents[j - 1]` applied during sample `k+j-1` (the
    /// last one held beyond the slice; NaN everywhere if it is empty). The same steps as the
    /// solver's prediction (latent heat, the NPM on a copy of the memory, the monotone envelope
    /// when it is on) without the derivatives: what the MPC predicts for those currents.
    pub fn predict_outputs(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        currents: &[f64],
        out: &mut [f64],
    ) {
        let Some(&last) = currents.last() else {
            out.fill(f64::NAN);
            return;
        };
        let span = Self::latent_span(npm, th);
        let dir = self.direction(npm);
        let mut mem = *x.memory;
        let mut t = x.t;
        let mut env = monotone_start(npm, &mem, t, dir);
        let mut y_prev = npm.step(&mut { mem }, t);
        for (j, slot) in out.iter_mut().enumerate() {
            let u = currents.get(j).copied().unwrap_or(last);
            let (next, _, _) = th.step_partials(t, u, x.r, self.settings.ts);
            let f = if span != 0.0 {
                th.latent_factor(next - t, npm.step(&mut { mem }, next) - y_prev, span)
            } else {
                1.0
            };
            let next = t + (next - t) * f;
            let moved = f64::from(i8::from(next > t) - i8::from(next < t));
            t = next;
            y_prev = npm.step(&mut mem, t);
            let (y, _) = monotone_envelope(&mut env, y_prev, UVec::zeros(), moved, dir);
            *slot = y + x.bias;
        }
    }

    /// The residual vector `e` and its Jacobian rows `de/dU` at `u`, written as `(e_i, row_i)`
    /// into `out` (for tests and cross-checks; `t_target` is the terminal term's target,
    /// ignored when the term is off). Returns the number of residuals,
    /// [`Self::n_residuals`]; entries beyond `out.len()` are dropped.
    pub fn residuals(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        t_target: f64,
        out: &mut [(f64, UVec)],
    ) -> usize {
        if x.setpoints.is_empty() {
            return 0;
        }
        let mut rows = Rows { out, n: 0 };
        let shape = (t_target, self.direction(npm), Self::latent_span(npm, th));
        self.predict(npm, th, x, u, shape, &mut rows);
        rows.n
    }

    /// The normalised cost (2.37) at `u` (plus the terminal term when enabled).
    pub fn cost(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        t_target: f64,
    ) -> f64 {
        if x.setpoints.is_empty() {
            return f64::NAN;
        }
        let shape = (t_target, self.direction(npm), Self::latent_span(npm, th));
        self.evaluate(npm, th, x, u, shape, CostOnly(0.0)).0
    }

    /// The model's cold-to-hot span ([`Npm::major_span`]) when the thermal model has latent
    /// heat, else 0 (no latent heat in the prediction).
    pub(super) fn latent_span(npm: &Npm, th: &ThermalParams) -> f64 {
        if th.latent_heat_j_per_g > 0.0 {
            npm.major_span()
        } else {
            0.0
        }
    }

    /// The direction the monotone envelope enforces (0: off).
    pub(super) fn direction(&self, npm: &Npm) -> f64 {
        if self.settings.monotone {
            npm.major_direction()
        } else {
            0.0
        }
    }

    /// Runs the prediction at `u` into `sink` and returns it: the cost alone ([`CostOnly`]) or
    /// the normal equations ([`Normal`]); `shape` is `(t_target, envelope direction, latent
    /// span)`.
    pub(super) fn evaluate<S: Sink>(
        &self,
        npm: &Npm,
        th: &ThermalParams,
        x: &MpcInput<'_>,
        u: &UVec,
        shape: (f64, f64, f64),
        mut sink: S,
    ) -> S {
        self.predict(npm, th, x, u, shape, &mut sink);
        sink
    }
}
