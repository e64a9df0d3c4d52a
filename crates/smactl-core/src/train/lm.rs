//! Levenberg-Marquardt training from deterministic random starts, and its result.

use super::*;

/// The result of [`train_curve`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainResult {
    /// Physical-unit weights, `[iw1, iw2, ib1, ib2, lw1, lw2, b]`: `mlp::value(w, T)` is strain.
    pub weights: Weights,
    /// RMS of `mlp::value(weights, T_k) - y_k` over the samples (physical units).
    pub rms: f64,
    /// LM iterations of the winning start.
    pub iterations: usize,
    /// Index of the winning start.
    pub start: usize,
    /// RMS residual reached by every start, in start order.
    pub start_rms: Vec<f64>,
    /// The winning weights in scaled units (before folding).
    pub scaled_weights: Weights,
    /// The scaling that was folded into `weights`.
    pub scaling: Scaling,
}

/// Sum of squared residuals of the scaled network `v` plus the weight decay `lambda |v|^2`.
fn cost(v: &Weights, x: &[f64], z: &[f64], lambda: f64) -> f64 {
    let sse: f64 = x
        .iter()
        .zip(z)
        .map(|(&xi, &zi)| {
            let r = mlp::value(v, xi) - zi;
            r * r
        })
        .sum();
    sse + lambda * v.norm_squared()
}

/// Cost, `J^T J` and `J^T e` at `v` (the decay adds `lambda I` and `lambda v`, as residuals
/// `sqrt(lambda) v` would).
fn linearise(v: &Weights, x: &[f64], z: &[f64], lambda: f64) -> (f64, Mat7, Weights) {
    let mut c = 0.0;
    let mut h = Mat7::zeros();
    let mut g = Weights::zeros();
    for (&xi, &zi) in x.iter().zip(z) {
        let e = mlp::eval(v, xi);
        let r = e.y - zi;
        c += r * r;
        h += e.dy_dw * e.dy_dw.transpose();
        g += e.dy_dw * r;
    }
    c += lambda * v.norm_squared();
    h += Mat7::identity() * lambda;
    g += v * lambda;
    (c, h, g)
}

/// A start: random hidden neurons, output weights by (slightly ridged) linear least squares.
fn initial_weights(rng: &mut SplitMix64, x: &[f64], z: &[f64]) -> Weights {
    let mut v = Weights::zeros();
    for k in 0..2 {
        let sign = if rng.next_u64() & 1 == 0 { 1.0 } else { -1.0 };
        let steep = sign * rng.range(2.0, 10.0);
        let centre = rng.range(-1.0, 1.0);
        v[k] = steep;
        v[k + 2] = -steep * centre;
    }
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (&xi, &zi) in x.iter().zip(z) {
        let phi = Vector3::new(
            mlp::logsig(v[0] * xi + v[2]),
            mlp::logsig(v[1] * xi + v[3]),
            1.0,
        );
        a += phi * phi.transpose();
        b += phi * zi;
    }
    // The ridge keeps two nearly identical neurons solvable.
    a += Matrix3::identity() * (1e-8 * x.len() as f64);
    match a.cholesky() {
        Some(ch) => {
            let o = ch.solve(&b);
            v[4] = o[0];
            v[5] = o[1];
            v[6] = o[2];
        }
        None => v[6] = z.iter().sum::<f64>() / z.len() as f64,
    }
    v
}

/// One LM run from `v`; returns the final weights and the iterations used.
fn levenberg_marquardt(
    mut v: Weights,
    x: &[f64],
    z: &[f64],
    s: &TrainSettings,
) -> (Weights, usize) {
    let m = x.len() as f64;
    let lambda = s.regularization * m;
    let (mut c, mut h, mut g) = linearise(&v, x, z, lambda);
    if !c.is_finite() {
        return (v, 0);
    }
    let mut mu = s.mu_init;
    let mut it = 0;
    while it < s.max_iterations {
        it += 1;
        if c == 0.0 || g.amax() / m <= s.grad_tolerance {
            break;
        }
        let mut next = None;
        while mu <= s.mu_max {
            let a = h + Mat7::identity() * mu;
            if let Some(ch) = a.cholesky() {
                let vn = v - ch.solve(&g);
                let cn = cost(&vn, x, z, lambda);
                if cn.is_finite() && cn < c {
                    next = Some((vn, cn));
                    break;
                }
            }
            mu *= 10.0;
        }
        let Some((vn, cn)) = next else { break };
        let reduction = (c - cn) / c;
        v = vn;
        mu = (mu * 0.1).max(1e-20);
        (c, h, g) = linearise(&v, x, z, lambda);
        if reduction <= s.tolerance {
            break;
        }
    }
    (v, it)
}

/// RMS of `mlp::value(w, t_k) - y_k`.
pub fn rms_residual(w: &Weights, t: &[f64], y: &[f64]) -> f64 {
    let sse: f64 = t
        .iter()
        .zip(y)
        .map(|(&ti, &yi)| {
            let r = mlp::value(w, ti) - yi;
            r * r
        })
        .sum();
    (sse / t.len() as f64).sqrt()
}

/// Trains one FOR-curve network on the samples `(t[k], y[k])` (temperature in C, strain).
///
/// Errors: mismatched lengths, fewer than 7 samples, a non-finite sample, constant temperature,
/// invalid settings. A start that diverges simply loses; the result is always finite.
pub fn train_curve(t: &[f64], y: &[f64], settings: &TrainSettings) -> Result<TrainResult, Error> {
    settings.validate()?;
    if t.len() != y.len() {
        return Err(Error::InvalidInput(format!(
            "t has {} samples but y has {}",
            t.len(),
            y.len()
        )));
    }
    if t.len() < N_WEIGHTS {
        return Err(Error::InvalidInput(format!(
            "a FOR-curve network has {N_WEIGHTS} weights and needs at least {N_WEIGHTS} samples, got {}",
            t.len()
        )));
    }
    for (name, v) in [("t", t), ("y", y)] {
        if let Some((k, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "{name}[{k}] = {x} is not finite"
            )));
        }
    }
    let sc = Scaling::from_samples(t, y)?;
    let x: Vec<f64> = t
        .iter()
        .map(|&ti| (ti - sc.t_center) / sc.t_scale)
        .collect();
    let z: Vec<f64> = y
        .iter()
        .map(|&yi| (yi - sc.y_center) / sc.y_scale)
        .collect();

    let mut best: Option<(f64, Weights, Weights, usize, usize)> = None;
    let mut start_rms = Vec::with_capacity(settings.starts);
    for k in 0..settings.starts {
        let mut rng =
            SplitMix64::new(settings.seed ^ (k as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        let v0 = initial_weights(&mut rng, &x, &z);
        let (v, iterations) = levenberg_marquardt(v0, &x, &z, settings);
        let w = sc.fold(&v);
        let r = rms_residual(&w, t, y);
        let r = if r.is_finite() { r } else { f64::INFINITY };
        start_rms.push(r);
        if best.as_ref().is_none_or(|b| r < b.0) {
            best = Some((r, w, v, iterations, k));
        }
    }
    let (rms, weights, scaled_weights, iterations, start) =
        best.ok_or_else(|| Error::Numerical("no start was run".into()))?;
    if !rms.is_finite() {
        return Err(Error::Numerical(
            "every start diverged to a non-finite residual".into(),
        ));
    }
    Ok(TrainResult {
        weights,
        rms,
        iterations,
        start,
        start_rms,
        scaled_weights,
        scaling: sc,
    })
}
