//! The whole control step never allocates: a counting global allocator around
//! `Controller::step` in every mode and preset, on valid, non-finite, out-of-range, stale and
//! diverging inputs, across mode switches, resets, the over-temperature cut and `step_batch`.
//!
//! Counts are per thread (the harness runs tests on several threads), so each test sees only its
//! own calls. Building controllers and vectors happens outside the counted closures; the wire in
//! the loop (thermal model + NPM) is inside them, which can only make a count larger.

use smactl_core::controller::{
    step_batch, Controller, ControllerSettings, Fault, Mode, Preview, StepInput, StepOutput,
};
use smactl_core::example::ExampleWire;
use smactl_core::model::ModelFile;
use smactl_core::preisach::example_npm;
use smactl_core::thermal::ThermalParams;
use std::hint::black_box;

mod common;
use common::allocations;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

const TS: f64 = 0.03;

fn controller(settings: ControllerSettings, mode: Mode) -> Controller {
    // With latent heat, so the estimate's and the prediction's latent steps are counted too.
    let th = ThermalParams {
        latent_heat_j_per_g: 16.0,
        ..ThermalParams::thesis()
    };
    let model = ModelFile::from_npm(th, &example_npm());
    let mut c = Controller::new(&model, settings).unwrap();
    c.set_mode(mode);
    c
}

/// Sample `k` of a scripted run around the measured strain `y`: mostly valid samples on a
/// slow setpoint sine, with every kind of bad input mixed in, and a stretch of 80 samples far
/// from the model (valid range, impossible innovation) that makes a filter diverge.
fn sample(k: usize, y: f64) -> StepInput {
    let sp = 0.02 + 0.012 * (k as f64 * TS * 0.3).sin();
    let mut x = StepInput {
        preview: Preview::NONE,
        strain: y,
        setpoint: sp,
        resistance_ohm: if k.is_multiple_of(2) { f64::NAN } else { 2.0 },
        valid: true,
        open_loop_a: 0.3 + 0.15 * (k as f64 * 0.01).sin(),
        // A camera's latency over the run's second half (0 to 12 periods: past the longest
        // compensated, the history full), unknown now and then.
        latency_s: if k < STEPS / 2 || k.is_multiple_of(13) {
            f64::NAN
        } else {
            (k % 9) as f64 * 1.5 * TS
        },
    };
    match k % 101 {
        7 => x.strain = f64::NAN,
        17 => x.strain = f64::INFINITY,
        27 => x.strain = 0.5,
        37 => x.valid = false,
        47 => x.setpoint = f64::NAN,
        57 => x.open_loop_a = f64::NAN,
        67 => x.resistance_ohm = -1.0,
        77 => x.resistance_ohm = f64::INFINITY,
        87 => x.open_loop_a = 1e300,
        97 => x.setpoint = -1e300,
        _ => {}
    }
    if (1500..1580).contains(&k) {
        x.strain = 0.11;
    }
    x
}

/// What a run did, so that a test of it cannot pass on a loop that did nothing.
#[derive(Default, Debug)]
struct Tally {
    ok: usize,
    sensor_invalid: usize,
    invalid_command: usize,
    over_temperature: usize,
    solve_failed: usize,
    ekf_updated: usize,
    ekf_rejected: usize,
    model_resets: usize,
    mpc_iterations: u64,
}

impl Tally {
    fn add(&mut self, o: &StepOutput) {
        match o.fault {
            Fault::None => self.ok += 1,
            Fault::SensorInvalid => self.sensor_invalid += 1,
            Fault::InvalidCommand => self.invalid_command += 1,
            Fault::OverTemperature => self.over_temperature += 1,
            Fault::SolveFailed => self.solve_failed += 1,
        }
        self.ekf_updated += usize::from(o.ekf_status == 0);
        self.ekf_rejected += usize::from(o.ekf_status == 2);
        self.model_resets += usize::from(o.model_reset);
        self.mpc_iterations += u64::from(o.mpc_iterations);
    }
}

const STEPS: usize = 4000;

/// Runs `STEPS` closed-loop steps of `c` on a wire, all counted; returns (allocations, tally).
fn run_counted(c: &mut Controller, seed: u64) -> (usize, Tally) {
    let mut wire = ExampleWire::new(1.1, 4e-4, seed);
    let mut tally = Tally::default();
    let mut u = 0.0;
    let n = allocations(|| {
        for k in 0..STEPS {
            let out = c.step(&sample(k, wire.step(u, TS)));
            tally.add(&out);
            u = out.command_a;
        }
    });
    (n, tally)
}

#[test]
fn the_counter_sees_allocations() {
    assert_eq!(allocations(|| {}), 0);
    let mut v: Vec<u64> = Vec::new();
    assert!(allocations(|| v.push(1)) >= 1);
    // A controller holds its tables on the heap: cloning one is seen.
    let c = controller(ControllerSettings::default(), Mode::Mpc);
    assert!(allocations(|| drop(black_box(c.clone()))) >= 1);
    // The same harness as the tests below, with one deliberate allocation in the loop, counts
    // exactly that one.
    let mut c = controller(ControllerSettings::default(), Mode::Mpc);
    let mut wire = ExampleWire::new(1.1, 4e-4, 1);
    let mut u = 0.0;
    let n = allocations(|| {
        for k in 0..200 {
            u = c.step(&sample(k, wire.step(u, TS))).command_a;
            if k == 100 {
                black_box(Box::new(u));
            }
        }
    });
    assert_eq!(n, 1);
}

#[test]
fn step_does_not_allocate_in_any_mode_or_preset() {
    for (preset, settings) in [
        ("default", ControllerSettings::default()),
        ("thesis", ControllerSettings::thesis()),
    ] {
        for mode in [Mode::Mpc, Mode::Pid, Mode::OpenLoop] {
            let mut c = controller(settings, mode);
            let (n, t) = run_counted(&mut c, 7);
            eprintln!("{preset} {mode:?}: {n} allocations, {t:?}");
            assert_eq!(n, 0, "{preset} {mode:?}: {n} allocations in {STEPS} steps");
            // The run went through the paths it claims to.
            assert!(t.ok > STEPS / 2, "{preset} {mode:?}: {t:?}");
            assert!(t.ekf_updated > STEPS / 4, "{preset} {mode:?}: {t:?}");
            assert!(t.invalid_command > 0, "{preset} {mode:?}: {t:?}");
            if mode == Mode::OpenLoop {
                // Open loop ignores the sensor; its bad inputs are the current's.
                assert_eq!(t.sensor_invalid, 0, "{t:?}");
            } else {
                assert!(t.sensor_invalid > 100, "{preset} {mode:?}: {t:?}");
            }
            if mode == Mode::Mpc {
                assert!(t.mpc_iterations > STEPS as u64, "{preset}: {t:?}");
                // A finite but absurd setpoint (-1e300) overflows the prediction's cost.
                assert!(t.solve_failed > 0, "{preset}: {t:?}");
            }
            if preset == "default" {
                // 80 impossible innovations in a row: rejected, then the model falls back.
                assert!(
                    t.ekf_rejected >= 50 && t.model_resets >= 1,
                    "{mode:?}: {t:?}"
                );
            }
        }
    }
}

#[test]
fn mode_switches_resets_and_the_thermal_cut_do_not_allocate() {
    let settings = ControllerSettings {
        temperature_limit_c: 80.0,
        temperature_resume_c: 60.0,
        ..ControllerSettings::default()
    };
    let mut c = controller(settings, Mode::Mpc);
    let mut wire = ExampleWire::new(1.1, 4e-4, 3);
    let mut tally = Tally::default();
    let modes = [Mode::Mpc, Mode::Pid, Mode::OpenLoop, Mode::Pid, Mode::Mpc];
    let mut u = 0.0;
    let n = allocations(|| {
        for k in 0..3000 {
            if k % 250 == 0 {
                c.set_mode(modes[(k / 250) % modes.len()]);
            }
            if k == 1234 {
                c.reset(f64::NAN);
            }
            let mut x = sample(k, wire.step(u, TS));
            // Full current in open loop heats past the limit.
            x.open_loop_a = 0.5;
            let out = c.step(&x);
            tally.add(&out);
            u = out.command_a;
        }
    });
    assert_eq!(n, 0, "{n} allocations");
    assert!(tally.over_temperature > 0, "{tally:?}");
    assert!(tally.ok > 1000, "{tally:?}");
}

#[test]
fn step_batch_does_not_allocate() {
    let n_act = 16;
    let mut ctrls: Vec<Controller> = (0..n_act)
        .map(|i| {
            let s = if i % 2 == 0 {
                ControllerSettings::default()
            } else {
                ControllerSettings::thesis()
            };
            controller(s, [Mode::Mpc, Mode::Pid, Mode::OpenLoop][i % 3])
        })
        .collect();
    let mut wires: Vec<ExampleWire> = (0..n_act)
        .map(|i| ExampleWire::new(1.1, 4e-4, i as u64))
        .collect();
    let mut inputs = vec![sample(0, 0.0); n_act];
    let mut outs = vec![ctrls[0].clone().step(&inputs[0]); n_act];
    let mut u = vec![0.0; n_act];
    let mut tally = Tally::default();
    let mut errors = 0;
    let n = allocations(|| {
        for k in 0..2000 {
            for (i, x) in inputs.iter_mut().enumerate() {
                *x = sample(k + 13 * i, wires[i].step(u[i], TS));
            }
            if step_batch(&mut ctrls, &inputs, &mut outs).is_err() {
                errors += 1;
            }
            for (ui, o) in u.iter_mut().zip(&outs) {
                *ui = o.command_a;
                tally.add(o);
            }
        }
    });
    assert_eq!(errors, 0);
    assert_eq!(n, 0, "{n} allocations in 2000 batch steps of {n_act}");
    assert!(tally.ok > 2000 * n_act / 2, "{tally:?}");
    assert!(
        tally.mpc_iterations > 0 && tally.sensor_invalid > 0,
        "{tally:?}"
    );
}

#[test]
fn a_length_mismatch_is_an_error() {
    // The error path formats a message (allocates): checked here, outside any count.
    let mut ctrls = vec![controller(ControllerSettings::default(), Mode::Mpc)];
    let inputs = [sample(0, 0.02); 2];
    let mut outs = vec![ctrls[0].clone().step(&inputs[0]); 1];
    assert!(step_batch(&mut ctrls, &inputs, &mut outs).is_err());
}
