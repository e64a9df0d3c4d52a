//! The simulated plant's step does not allocate: a counting global allocator around
//! `Plant::step` (the same scheme as `no_alloc.rs`; a separate binary so that each file owns
//! its allocator).

use smactl_core::plant::{Disturbance, Plant, PlantParams};

mod common;
use common::allocations;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn plant_step_does_not_allocate() {
    for params in [PlantParams::flexinol_90c(), PlantParams::grains_90c_wide()] {
        step_without_allocating(params);
    }
}

fn step_without_allocating(params: PlantParams) {
    let mut plant = Plant::new(params, 1).unwrap();
    // Events are allocated when scheduled, never when applied.
    plant
        .schedule(
            3.0,
            Disturbance::Cooling {
                factor: 1.6,
                fluctuation_rms: 0.15,
            },
        )
        .unwrap();
    plant
        .schedule(6.0, Disturbance::Load { delta_n: 0.5 })
        .unwrap();
    let mut sink = 0.0;
    let n = allocations(|| {
        // Through the heating transformation, disturbances, minor loops, faults.
        for k in 0..1000 {
            let current = match k % 97 {
                0 => f64::NAN,
                1 => 1e9,
                _ => 0.4 + 0.06 * (k as f64 * 0.02).sin(),
            };
            let s = plant.step(current, 0.03);
            sink += s.strain + s.xi;
        }
        sink += plant.step(0.3, f64::INFINITY).strain;
    });
    assert!(sink.is_finite());
    assert_eq!(
        n,
        0,
        "Plant::step allocated {n} times ({:?})",
        params.family()
    );
}

#[test]
fn plant_step_drive_does_not_allocate() {
    use smactl_core::thermal::{Drive, InputKind};
    let mut plant = Plant::new(PlantParams::flexinol_90c(), 2).unwrap();
    let drives = [
        Drive::pwm(12.0),
        Drive::new(InputKind::Voltage, 0.0),
        Drive::new(InputKind::Power, 0.0),
    ];
    let mut sink = 0.0;
    let n = allocations(|| {
        for k in 0..900 {
            let d = drives[k % 3];
            let u = match (d.kind, k % 89) {
                (_, 0) => f64::NAN,
                (_, 1) => -1.0,
                (InputKind::Pwm, _) => 0.01 + 0.005 * (k as f64 * 0.02).sin(),
                (InputKind::Voltage, _) => 0.8 + 0.1 * (k as f64 * 0.02).sin(),
                _ => 0.3 + 0.05 * (k as f64 * 0.02).sin(),
            };
            let s = plant.step_drive(d, u, 0.03);
            sink += s.strain + s.xi + s.current_a;
        }
    });
    assert!(sink.is_finite());
    assert_eq!(n, 0, "Plant::step_drive allocated {n} times");
}
