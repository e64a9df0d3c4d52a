//! The step with any inputs: the bytes are read as (mode, then per step: strain, setpoint,
//! resistance, open-loop current, valid) f64s; the safety contract holds at every step.
#![no_main]
use libfuzzer_sys::fuzz_target;
use smactl_core::controller::{Controller, ControllerSettings, Mode, Preview, StepInput};

#[path = "common.rs"]
mod common;

fn f64s(data: &[u8]) -> impl Iterator<Item = f64> + '_ {
    data.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut c = Controller::new(&common::model(), ControllerSettings::default()).unwrap();
    c.set_mode([Mode::Mpc, Mode::Pid, Mode::OpenLoop][mode as usize % 3]);
    let xs: Vec<f64> = f64s(rest).collect();
    for w in xs.chunks_exact(5).take(64) {
        let x = StepInput {
            strain: w[0],
            setpoint: w[1],
            preview: Preview::from_slice(&xs[..xs.len().min(8)]),
            resistance_ohm: w[2],
            valid: w[4].is_sign_positive(),
            open_loop_a: w[3],
            latency_s: f64::NAN,
        };
        common::check_step(&mut c, &x);
    }
});
