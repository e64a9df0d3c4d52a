//! The grains family's phase and convection (docs/plant.md, "The grains family").
//!
//! The wire is `n` grains ([`PlantParams::grain_count`], at most [`MAX_GRAINS`]). Grain `i`
//! holds its own austenite fraction `phi_i` and, drawn once from the parameters (seeded by
//! [`PlantParams::grain_seed`]), its heating start `h_i`, its cooling start `c_i <= h_i`, its
//! relative transformation strain `o_i` (its orientation; mean 1) and its rate limit `r_i`. At
//! stress `sigma` its temperatures move by `(sigma - sigma_ref) o_i / C` (Clausius-Clapeyron with
//! the grain's own slope `C / o_i`), and the interaction `lambda` moves every grain by
//! `lambda (f - 1/2)` (f the wire's austenite fraction: the elastic energy transformed grains
//! store in their neighbours). With `x = T - (sigma - sigma_ref) o_i / C - lambda (f - 1/2)`,
//! `w` the grain's width, per substep of `h`
//!
//! ```text
//! lo_i = clamp((x - h_i) / w, 0, 1)        (heated past its start: at least this austenite)
//! hi_i = clamp((x - c_i) / w + 1, 0, 1)    (cooled past its start: at most this austenite)
//! phi_i += clamp(clamp(phi_i, lo_i, hi_i) - phi_i, -r_i h, r_i h)
//! ```
//!
//! The wire's austenite fraction is the mean of `phi_i`, its transformation strain
//! `eps_L mean(o_i (1 - phi_i))`. Nothing here is a memory staircase: the stress that sets every
//! grain's temperatures is the spring's, which depends on the fraction transformed, on the
//! temperature and on the load; grains of different orientation move differently under it; and
//! a grain that has not finished when the input turns stays where the rate limit left it.

use super::*;
use crate::Error;
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// One value per grain (the tail past the grain count is unused).
type GrainVec = SVector<f64, MAX_GRAINS>;

/// Kinematic viscosity of air at 300 K, m^2/s (Incropera & DeWitt, Table A.4: 15.89e-6).
const AIR_NU_300: f64 = 15.89e-6;
/// Exponent of `nu ~ T^a` through Table A.4's 300 K and 400 K values (15.89e-6, 26.41e-6).
const AIR_NU_EXPONENT: f64 = 1.766;
/// Thermal conductivity of air at 300 K, W/(m K) (Table A.4: 0.0263).
const AIR_K_300: f64 = 0.0263;
/// Exponent of `k ~ T^b` through Table A.4's 300 K and 400 K values (0.0263, 0.0338).
const AIR_K_EXPONENT: f64 = 0.872;
/// Prandtl number of air (Table A.4: 0.707 at 300 K, 0.690 at 400 K).
const AIR_PR: f64 = 0.70;
/// Standard gravity, m/s^2.
const GRAVITY: f64 = 9.80665;

/// Free-air natural-convection coefficient of a horizontal cylinder, W/(m^2 K), by the
/// Churchill-Chu correlation `Nu = (0.60 + 0.387 Ra^(1/6) / (1 + (0.559 / Pr)^(9/16))^(8/27))^2`
/// (Churchill & Chu, Int. J. Heat Mass Transfer 18 (1975) 1049; Incropera & DeWitt (9.34), valid
/// for Ra <= 1e12), air properties at the film temperature, times the parameters'
/// `convection_factor`. Not the controller's `h0 + h2 T^2` and not the Preisach family's power
/// law: Nu tends to 0.36 as the excess temperature goes to 0.
#[inline]
pub(super) fn natural_convection(p: &PlantParams, temp: f64) -> f64 {
    let film = (0.5 * (temp + p.ambient_c) + KELVIN).max(50.0);
    let r = film / 300.0;
    let nu = AIR_NU_300 * r.powf(AIR_NU_EXPONENT);
    let k = AIR_K_300 * r.powf(AIR_K_EXPONENT);
    let d = p.diameter_m;
    let ra = GRAVITY * (temp - p.ambient_c).abs() * d * d * d * AIR_PR / (film * nu * nu);
    let pr_term = (1.0 + (0.559 / AIR_PR).powf(9.0 / 16.0)).powf(8.0 / 27.0);
    let nu_d = 0.60 + 0.387 * ra.powf(1.0 / 6.0) / pr_term;
    p.convection_factor * nu_d * nu_d * k / d
}

/// The grains' constants, drawn from the parameters (rebuilt on restore, not stored).
#[derive(Clone, Debug, PartialEq)]
struct Draw {
    /// Heating start at `sigma_ref`, C.
    heat: GrainVec,
    /// Cooling start at `sigma_ref`, C (`<= heat`).
    cool: GrainVec,
    /// The grain's temperature shift per Pa, `o_i / C`, K/Pa.
    shift: GrainVec,
    /// The grain's share of the wire's transformation strain, `eps_L o_i / n`.
    strain: GrainVec,
    /// Rate limit, 1/s.
    rate: GrainVec,
}

impl Default for Draw {
    fn default() -> Self {
        Self {
            heat: GrainVec::zeros(),
            cool: GrainVec::zeros(),
            shift: GrainVec::zeros(),
            strain: GrainVec::zeros(),
            rate: GrainVec::zeros(),
        }
    }
}

/// A standard normal deviate truncated to +-2.5 (redrawn; 0 after 64 misses, never reached in
/// practice).
fn truncated_normal(rng: &mut Rng) -> f64 {
    for _ in 0..64 {
        let z = rng.normal();
        if z.abs() <= 2.5 {
            return z;
        }
    }
    0.0
}

impl Draw {
    /// The grains of `p`: heating starts normal with `as_c` and `af_c - w` at -2 and +2 RMS (the
    /// wire's heating transformation then runs from about `as_c` to `af_c`), cooling starts
    /// likewise between `mf_c + w` and `ms_c`, correlated with the heating start by
    /// `grain_correlation` (a pair with the cooling start above the heating start is redrawn),
    /// orientations `1 + grain_orientation_rms z` scaled to mean 1, rates `grain_rate_per_s (1 +
    /// grain_rate_rms z)`, every z truncated at 2.5.
    fn of(p: &PlantParams) -> Self {
        let mut d = Self::default();
        let n = (p.grain_count as usize).min(MAX_GRAINS);
        let mut rng = Rng::new((p.grain_seed as u64) ^ 0x6A09_E667_F3BC_C908);
        // The interaction moves every grain by -lambda/2 (all martensite) to +lambda/2 (all
        // austenite), so the starts are drawn inside the windows less lambda and the width.
        let (w, lambda) = (p.grain_width_k, p.grain_interaction_k);
        let (mu_h, sd_h) = (
            0.5 * (p.as_c + p.af_c - w),
            0.25 * (p.af_c - w - p.as_c - lambda),
        );
        let (mu_c, sd_c) = (
            0.5 * (p.ms_c + p.mf_c + w),
            0.25 * (p.ms_c - p.mf_c - w - lambda),
        );
        let rho = p.grain_correlation;
        let rho_c = (1.0 - rho * rho).max(0.0).sqrt();
        let mut orientation = GrainVec::zeros();
        for i in 0..n {
            let (mut heat, mut cool) = (mu_h, mu_c.min(mu_h));
            for _ in 0..64 {
                let za = truncated_normal(&mut rng);
                let zb = truncated_normal(&mut rng);
                let (h, c) = (mu_h + sd_h * za, mu_c + sd_c * (rho * za + rho_c * zb));
                if c <= h {
                    (heat, cool) = (h, c);
                    break;
                }
            }
            d.heat[i] = heat;
            d.cool[i] = cool;
            orientation[i] = (1.0 + p.grain_orientation_rms * truncated_normal(&mut rng)).max(0.1);
            d.rate[i] =
                p.grain_rate_per_s * (1.0 + p.grain_rate_rms * truncated_normal(&mut rng)).max(0.1);
        }
        let mean = orientation.rows(0, n).sum() / n.max(1) as f64;
        for i in 0..n {
            let o = orientation[i] / mean;
            d.shift[i] = o / p.cc_slope_pa_per_k;
            d.strain[i] = p.eps_l * o / n as f64;
        }
        d
    }
}

/// The grains family's phase state: every grain's austenite fraction, with the wire's fraction
/// and transformation strain that follow from them. Serialised as the fractions only (the
/// grains themselves are redrawn from the parameters on restore: [`Grains::restore`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grains {
    #[serde(skip)]
    draw: Draw,
    #[serde(skip)]
    count: usize,
    #[serde(skip)]
    fraction: f64,
    #[serde(skip)]
    transformation_strain: f64,
    /// Austenite fraction of each grain, in [0, 1] (0 past the count).
    austenite: GrainVec,
}

impl Grains {
    /// The grains of `p`, all martensite.
    pub(super) fn new(p: &PlantParams) -> Self {
        let mut g = Self {
            draw: Draw::of(p),
            count: (p.grain_count as usize).min(MAX_GRAINS),
            fraction: 0.0,
            transformation_strain: 0.0,
            austenite: GrainVec::zeros(),
        };
        g.total();
        g
    }

    /// Rebuilds the grains of `p` under the fractions read from a snapshot; an out-of-range
    /// fraction is an error.
    pub(super) fn restore(&mut self, p: &PlantParams) -> Result<(), Error> {
        self.draw = Draw::of(p);
        self.count = (p.grain_count as usize).min(MAX_GRAINS);
        let ok = self
            .austenite
            .iter()
            .enumerate()
            .all(|(i, &a)| (0.0..=1.0).contains(&a) && (i < self.count || a == 0.0));
        if !ok {
            return Err(Error::Model(
                "plant snapshot: a grain's austenite fraction is outside [0, 1] (or set past the \
                 grain count)"
                    .into(),
            ));
        }
        self.total();
        Ok(())
    }

    /// The wire's fraction and transformation strain from the grains'.
    fn total(&mut self) {
        let (mut f, mut eps) = (0.0, 0.0);
        for i in 0..self.count {
            let a = self.austenite[i];
            f += a;
            eps += self.draw.strain[i] * (1.0 - a);
        }
        self.fraction = f / self.count.max(1) as f64;
        self.transformation_strain = eps;
    }

    /// Number of grains.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Austenite fraction of the wire (the mean over the grains).
    pub fn austenite(&self) -> f64 {
        self.fraction
    }

    /// Transformation strain of the wire, `eps_L mean(o_i (1 - phi_i))`.
    pub fn transformation_strain(&self) -> f64 {
        self.transformation_strain
    }

    /// Austenite fraction of grain `i` (0 past the count).
    pub fn grain(&self, i: usize) -> f64 {
        if i < self.count {
            self.austenite[i]
        } else {
            0.0
        }
    }

    /// Heating and cooling start of grain `i` at stress `sigma` and the present fraction, C
    /// (`None` past the count).
    pub fn temperatures(&self, p: &PlantParams, i: usize, sigma: f64) -> Option<(f64, f64)> {
        (i < self.count).then(|| {
            let s = (sigma - p.sigma_ref_pa) * self.draw.shift[i]
                + p.grain_interaction_k * (self.fraction - 0.5);
            (self.draw.heat[i] + s, self.draw.cool[i] + s)
        })
    }

    /// Moves every grain for `h` s at temperature `temp` and stress `sigma` (its bounds on the
    /// branch it is on, within its rate limit; `h = inf` settles without the limit). No
    /// allocation, no panic (the variable bounds by min/max, not clamp).
    #[inline]
    pub(super) fn advance(&mut self, p: &PlantParams, temp: f64, sigma: f64, h: f64) {
        let inv_w = 1.0 / p.grain_width_k;
        let ds = sigma - p.sigma_ref_pa;
        let t = temp - p.grain_interaction_k * (self.fraction - 0.5);
        let d = &self.draw;
        let (mut f, mut eps) = (0.0, 0.0);
        for i in 0..self.count {
            let x = t - ds * d.shift[i];
            let lo = ((x - d.heat[i]) * inv_w).clamp(0.0, 1.0);
            let hi = ((x - d.cool[i]) * inv_w + 1.0).clamp(0.0, 1.0);
            let phi = self.austenite[i];
            let step = d.rate[i] * h;
            let next = phi + (phi.max(lo).min(hi) - phi).max(-step).min(step);
            self.austenite[i] = next;
            f += next;
            eps += d.strain[i] * (1.0 - next);
        }
        self.fraction = f / self.count.max(1) as f64;
        self.transformation_strain = eps;
    }
}
