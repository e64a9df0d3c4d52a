//! What every target asserts of a controller it built: the step's safety contract (a finite
//! command, zero on a fault, never above `u_max_a`) on a few plausible samples.

use smactl_core::controller::{Controller, Fault, Preview, StepInput};
use smactl_core::model::ModelFile;
use smactl_core::preisach::example_npm;
use smactl_core::thermal::ThermalParams;

pub fn model() -> ModelFile {
    ModelFile::from_npm(ThermalParams::thesis(), &example_npm())
}

pub fn check_step(c: &mut Controller, x: &StepInput) {
    let out = c.step(x);
    let u = out.command_a;
    assert!(
        u.is_finite() && (0.0..=c.settings().u_max_a).contains(&u),
        "command {u}"
    );
    if out.fault != Fault::None {
        assert_eq!(u, 0.0);
    }
    assert!(c.temperature().is_finite());
}

pub fn drive(c: &mut Controller) {
    for k in 0..4 {
        let x = StepInput {
            strain: 0.01 + 0.003 * k as f64,
            setpoint: 0.02,
            preview: Preview::NONE,
            resistance_ohm: 2.0,
            valid: true,
            open_loop_a: 0.3,
            latency_s: f64::NAN,
        };
        check_step(c, &x);
    }
}
