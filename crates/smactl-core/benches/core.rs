//! Criterion benchmarks of the hot path, one group per component plus the whole control step.

use criterion::{criterion_group, criterion_main, Criterion};
use smactl_core::plant::{Plant, PlantParams};
use smactl_core::{classical::ClassicalPreisach, mlp, thermal::ThermalParams, train};

use smactl_core::ekf::{Anpm, EkfSettings};
use std::hint::black_box;

// ---- mpc, pid ----

use smactl_core::mpc::{Mpc, MpcInput, MpcSettings};
use smactl_core::pid::{Pid, PidSettings};
use smactl_core::preisach::example_npm;

fn bench_mpc(c: &mut Criterion) {
    let npm = example_npm();
    let th = ThermalParams::thesis();
    // Heated to 90 C and cooling back to 80 C: on a descending branch, mid-hysteresis.
    let mut mem = npm.init(31.0);
    for t in [60.0, 90.0, 80.0] {
        npm.step(&mut mem, t);
    }
    for (name, s) in [
        ("mpc/solve_thesis", MpcSettings::thesis()),
        ("mpc/solve_default", MpcSettings::default()),
    ] {
        let mpc = Mpc::new(s).unwrap();
        let x = MpcInput {
            t: 80.0,
            memory: &mem,
            u_prev: 0.35,
            r: 2.0,
            bias: 0.0005,
            setpoints: &[0.02],
            t_hold: f64::NAN,
        };
        c.bench_function(name, |b| b.iter(|| mpc.solve(&npm, &th, black_box(&x))));
    }
}

fn bench_pid(c: &mut Criterion) {
    let mut pid = Pid::new(PidSettings::default()).unwrap();
    let mut k = 0u32;
    c.bench_function("pid/step", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let y = 0.02 + 1e-4 * f64::from(k % 7);
            pid.step(black_box(0.021), black_box(y), 0.0)
        })
    });
}

fn bench_mlp(c: &mut Criterion) {
    let w = mlp::Weights::from([0.2, 0.15, -16.0, -12.0, -0.03, -0.01, 0.045]);
    c.bench_function("mlp/eval", |b| {
        b.iter(|| mlp::eval(black_box(&w), black_box(80.0)))
    });
}

fn bench_thermal(c: &mut Criterion) {
    let p = ThermalParams::thesis();
    c.bench_function("thermal/step_partials", |b| {
        b.iter(|| p.step_partials(black_box(60.0), black_box(0.3), 2.0, 0.03))
    });
}

/// 13 levels as in the thesis (30..120 C), a Preisach-consistent SMA-like table, and a slow
/// sine of temperature with nested reversals so the memory holds several extrema.
fn bench_classical(c: &mut Criterion) {
    let levels: Vec<f64> = (0..13).map(|i| 30.0 + 7.5 * i as f64).collect();
    let major = |t: f64| 0.04 / (1.0 + ((t - 75.0) / 8.0).exp());
    let table: Vec<Vec<f64>> = (0..13)
        .map(|i| {
            (0..=i)
                .map(|j| {
                    major(levels[i])
                        + 0.5 * (major(levels[j]) - major(levels[i])) * (j as f64 / 12.0)
                })
                .collect()
        })
        .collect();
    let m = ClassicalPreisach::new(levels, table).expect("valid table");
    let inputs: Vec<f64> = (0..1000)
        .map(|k| {
            let k = k as f64;
            75.0 + 40.0 * (k * 0.013).sin() + 6.0 * (k * 0.21).sin()
        })
        .collect();
    let mut s = m.init_state(30.0).expect("finite t0");
    let mut k = 0;
    c.bench_function("classical/step", |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            m.step(&mut s, black_box(inputs[k]))
        })
    });
}

/// One FOR curve, 200 noisy samples (deterministic pseudo-noise, ~4e-4), default settings.
fn bench_train(c: &mut Criterion) {
    let t: Vec<f64> = (0..200).map(|k| 30.0 + 90.0 * k as f64 / 199.0).collect();
    let y: Vec<f64> = t
        .iter()
        .enumerate()
        .map(|(k, &ti)| {
            let noise =
                4e-4 * 1.7 * (2.0 * ((k as f64 * 12.9898).sin() * 43758.5453).fract().abs() - 1.0);
            0.04 / (1.0 + ((ti - 70.0) / 6.0).exp()) + noise
        })
        .collect();
    let settings = train::TrainSettings::default();
    let mut g = c.benchmark_group("train");
    g.sample_size(10);
    g.bench_function("curve", |b| {
        b.iter(|| train::train_curve(black_box(&t), black_box(&y), &settings))
    });
    g.finish();
}

/// One ANPM update with n = 2 iterations (default guards) on an anchored FOA branch; the
/// measurement alternates around the prediction so the filter keeps working.
fn bench_ekf(c: &mut Criterion) {
    let npm = example_npm();
    let settings = EkfSettings {
        iterations: 2,
        ..EkfSettings::default()
    };
    let mut anpm = Anpm::new(npm.clone(), settings).expect("valid settings");
    let mut mem = npm.init(30.0);
    for t in [110.0, 60.0, 80.0] {
        npm.step(&mut mem, t);
    }
    let y0 = npm.step(&mut mem, 80.0);
    let mut k = 0u64;
    c.bench_function("ekf/update_n2", |b| {
        b.iter(|| {
            k += 1;
            let dy = if k.is_multiple_of(2) { 4e-4 } else { -4e-4 };
            anpm.update(black_box(&mem), black_box(80.0), black_box(y0 + dy))
        })
    });
}

/// One 30 ms control period of the simulated wire (30 substeps of 1 ms), driven by a slow
/// sine through the middle of the transformation so that the phase solve is exercised.
/// Simulated seconds per wall second = 0.03 s / the time per iteration.
/// The same for the grains family's 128-grain `grains_90c` (`plant/grains_step_30ms`), whose
/// heating transformation sits about 10 mA lower: the same sine crosses it.
fn bench_plant(c: &mut Criterion) {
    for (name, params) in [
        ("plant/step_30ms", PlantParams::flexinol_90c()),
        ("plant/grains_step_30ms", PlantParams::grains_90c()),
    ] {
        let mut plant = Plant::new(params, 1).expect("preset plant");
        for _ in 0..1000 {
            plant.step(0.42, 0.03);
        }
        let mut k = 0u64;
        c.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                let current = 0.4 + 0.05 * (k as f64 * 0.03 * 0.2).sin();
                plant.step(black_box(current), black_box(0.03))
            })
        });
    }
}

criterion_group!(
    benches,
    bench_mlp,
    bench_thermal,
    bench_classical,
    bench_train,
    bench_ekf,
    bench_mpc,
    bench_pid,
    bench_plant
);

criterion_main!(benches, sensing_benches);

fn bench_sensing(c: &mut Criterion) {
    use smactl_core::sensing::{
        model_matrix, BridgeParams, Calibration, DriftGains, DriftModel, DriftState, SensorChain,
        ShaftSections, Volts4,
    };
    let bridges = [BridgeParams::thesis(); 4];
    let sections = ShaftSections::tube(193e9, 8e-3, 0.45e-3, 0.06);
    let t = model_matrix(&bridges, &sections, -0.305, -0.288).expect("valid shaft");
    let cal = Calibration::new(t, Volts4::new(0.0123, -0.0207, 0.0311, -0.0084)).expect("finite");
    let v = Volts4::new(0.05, -0.03, 0.02, 0.01);
    c.bench_function("sensing/apply", |b| b.iter(|| cal.apply(black_box(&v))));
    let drift = DriftModel::new([8.0, 140.0], DriftGains::repeat(1e-3)).expect("valid drift");
    let mut chain = SensorChain::new(
        bridges,
        cal,
        Some(drift),
        DriftState { x: [1.0, 1.0] },
        DriftState::default(),
    )
    .expect("valid chain");
    c.bench_function("sensing/chain_step", |b| {
        b.iter(|| chain.step(black_box(&v), 0.004, 1.0))
    });
}

criterion_group!(sensing_benches, bench_sensing);
