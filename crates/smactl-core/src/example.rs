//! Fixtures for examples, tests and benchmarks, not for control: [`ExampleWire`], a closed
//! loop's plant built from the controller's own equations; [`steep_npm`], the example model
//! with steeper transformations; [`tracking`], closed-loop MPC runs on such wires, which the
//! MPC's tests and `examples/mpc_search.rs`, `examples/mpc_report.rs` share; [`adaptation`],
//! the ANPM's adaptation experiment, shared by the EKF's tests and `examples/ekf_tuning.rs`.

pub mod adaptation;
#[cfg(test)]
mod tests;
pub mod tracking;

use crate::controller::{Preview, StepInput};
use crate::mlp::{logsig, Weights};
use crate::preisach::{example_npm, CurveTable, Memory, Npm};
use crate::rng::Rng;
use crate::thermal::ThermalParams;

/// A step's input for a valid strain reading and a setpoint: no preview, no resistance reading,
/// no open-loop current (what the closed loops of the tests and benchmarks feed).
pub fn input(strain: f64, setpoint: f64) -> StepInput {
    StepInput {
        preview: Preview::NONE,
        strain,
        setpoint,
        resistance_ohm: f64::NAN,
        valid: true,
        open_loop_a: 0.0,
        latency_s: f64::NAN,
    }
}

/// A wire made of the model's own equations: Table 2.1's thermal model (convection scaled) and
/// [`example_npm`], with Gaussian strain noise. The simulated plant ([`crate::plant`]) is the
/// realistic one; this is the small, exactly known loop tests and benchmarks close.
#[derive(Clone, Debug)]
pub struct ExampleWire {
    th: ThermalParams,
    npm: Npm,
    mem: Memory,
    t: f64,
    noise: f64,
    rng: Rng,
}

impl ExampleWire {
    /// At ambient temperature on the major loop; `convection` multiplies `h0` and `h2` (1:
    /// exactly the controller's model), `noise` is the strain noise RMS (0: none), `seed` the noise's.
    pub fn new(convection: f64, noise: f64, seed: u64) -> Self {
        let th = ThermalParams::thesis().with_convection_scale(convection);
        let npm = example_npm();
        Self {
            mem: npm.init(th.ambient_c),
            npm,
            th,
            t: th.ambient_c,
            noise,
            rng: Rng::new(seed),
        }
    }

    /// Applies `u` (A) for one period `ts` (s) and returns the measured strain.
    pub fn step(&mut self, u: f64, ts: f64) -> f64 {
        self.t = self.th.step(self.t, u, self.th.resistance_ohm, ts);
        let y = self.npm.step(&mut self.mem, self.t);
        if self.noise > 0.0 {
            y + self.noise * self.rng.normal()
        } else {
            y
        }
    }

    /// The wire's temperature, C.
    pub fn temperature(&self) -> f64 {
        self.t
    }
}

/// The synthetic model of [`example_npm`] with transformations `k` times as steep (`k = 1`:
/// that model, bit for bit), so that the dead bands between the branches are flatter (dy/dT
/// there smaller by orders of magnitude). `k` must be finite and positive.
pub fn steep_npm(k: f64) -> Npm {
    let levels: Vec<f64> = (0..13).map(|i| 30.0 + 8.0 * i as f64).collect();
    let (a1, a2, c) = (0.3 * k, 0.2 * k, 0.25 * k);
    // Heating: falls from the level's strain toward 0 around 85 C.
    let foa: Vec<Weights> = levels
        .iter()
        .map(|&l| {
            let start = 0.04 * (1.0 - logsig(c * (l - 65.0)));
            Weights::from([
                a1,
                a2,
                -a1 * 85.0,
                -a2 * 90.0,
                -start * 0.7,
                -start * 0.3,
                start,
            ])
        })
        .collect();
    // Cooling: rises from the level's strain toward 0.04 around 65 C.
    let fod: Vec<Weights> = levels
        .iter()
        .map(|&l| {
            let gap = 0.04 * logsig(c * (l - 85.0));
            Weights::from([
                -a1,
                -a2,
                a1 * 65.0,
                a2 * 60.0,
                gap * 0.7,
                gap * 0.3,
                0.04 - gap,
            ])
        })
        .collect();
    // Both tables are built sorted, finite and of equal length, so construction cannot fail.
    Npm::new(
        CurveTable::new("foa", levels.clone(), foa).expect("example FOA table is valid"),
        CurveTable::new("fod", levels, fod).expect("example FOD table is valid"),
        0.0,
    )
    .expect("example model is valid")
}
