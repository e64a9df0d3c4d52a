//! The hot path does not allocate: a counting global allocator around the per-step calls.
//!
//! Counts are per thread (the test harness runs tests on several threads), so each test
//! measures only its own calls. Set-up (building models, vectors) happens outside the
//! measured closures. Add a test per hot-path component.

use smactl_core::mpc::{Mpc, MpcInput, MpcSettings};
use smactl_core::pid::{Pid, PidSettings};
use smactl_core::preisach::example_npm;
use smactl_core::thermal::ThermalParams;

mod common;
use common::allocations;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn the_counter_sees_allocations() {
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
}

#[test]
fn npm_step_does_not_allocate() {
    let npm = example_npm();
    let mut m = npm.init(30.0);
    let n = allocations(|| {
        for k in 0..2000 {
            // Nested reversals, wiping-out and memory overflow all happen here.
            let t = 75.0 + 50.0 * 0.998f64.powi(k) * if k % 2 == 0 { 1.0 } else { -1.0 };
            std::hint::black_box(npm.step_slope(&mut m, t));
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn mpc_solve_does_not_allocate() {
    let npm = example_npm();
    let th = ThermalParams::thesis();
    let mut preview = [0.0; 64];
    for (j, v) in preview.iter_mut().enumerate() {
        *v = 0.02 + 0.01 * (j as f64 * 0.1).sin();
    }
    let nan = [f64::NAN];
    for settings in [MpcSettings::thesis(), MpcSettings::default()] {
        let mpc = Mpc::new(settings).unwrap();
        let mut mem = npm.init(31.0);
        let mut t = 31.0;
        let mut u_prev = 0.15;
        let n = allocations(|| {
            for k in 0..500 {
                let sp: &[f64] = match k % 3 {
                    0 => &[0.01],
                    1 => &preview,
                    _ => &[0.035],
                };
                let x = MpcInput {
                    t,
                    memory: &mem,
                    u_prev,
                    r: 2.0,
                    bias: 0.001,
                    setpoints: sp,
                    t_hold: f64::NAN,
                };
                let sol = mpc.solve(&npm, &th, &x);
                u_prev = sol.u;
                t = th.step(t, sol.u, 2.0, 0.03);
                npm.step(&mut mem, t);
            }
            // Faults take the same allocation-free path.
            let bad = MpcInput {
                t: f64::NAN,
                memory: &mem,
                u_prev,
                r: 2.0,
                bias: 0.0,
                setpoints: &nan,
                t_hold: f64::NAN,
            };
            std::hint::black_box(mpc.solve(&npm, &th, &bad));
        });
        assert_eq!(n, 0, "{settings:?}");
    }
}

#[test]
fn pid_step_does_not_allocate() {
    let mut pid = Pid::new(PidSettings::default()).unwrap();
    let n = allocations(|| {
        pid.bumpless(0.3, 0.02, 0.02, 0.0);
        for k in 0..5000 {
            let y = 0.02 + 0.01 * (k as f64 * 0.01).sin();
            std::hint::black_box(pid.step(0.025, y, 0.0));
        }
        std::hint::black_box(pid.step(f64::NAN, 0.0, 0.0));
    });
    assert_eq!(n, 0);
}
