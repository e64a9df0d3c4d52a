//! Criterion benchmarks of the whole control step (`Controller::step`: thermal estimate, NPM
//! step, ANPM update, output correction, MPC or PID, safety) and of the batch step.
//!
//! The state is realistic: each controller is first run in closed loop on a wire for 10 s, then
//! 30 s more are recorded (its inputs and its commands). The benchmark replays those inputs from
//! the snapshot taken after the warm-up, so every timed step is exactly a step of that closed
//! loop (checked bit for bit on the first pass); at the end of the recording the controller is
//! restored from the snapshot outside the timed region.
//!
//! The wire is the controller's model (Table 2.1 thermal model + `preisach::example_npm`) with
//! 10 % more convection than the model assumes, and the thesis camera's measurement noise
//! (0.04 mm on 10 cm: 4e-4 strain RMS), so the filter always has something to adapt to. The
//! setpoint is the 0.05 Hz sine of the thesis's experiments, 0.008 to 0.032 strain, through
//! both transformations.
//!
//! `cargo bench -p smactl-core --bench control_step`. Actuators per core at 30 ms =
//! 30 ms / (time per actuator in `step_batch`).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use smactl_core::controller::{
    step_batch, Controller, ControllerSettings, Mode, Preview, StepInput,
};
use smactl_core::controller::{Fault, StepOutput};
use smactl_core::example::{input, ExampleWire};
use smactl_core::model::ModelFile;
use smactl_core::preisach::example_npm;
use smactl_core::thermal::ThermalParams;
use std::hint::black_box;
use std::time::{Duration, Instant};

const TS: f64 = 0.03;
const WARMUP_STEPS: usize = 333;
const RECORD_STEPS: usize = 1000;

fn setpoint(k: usize, phase: f64) -> f64 {
    0.02 + 0.012 * (2.0 * std::f64::consts::PI * 0.05 * k as f64 * TS + phase).sin()
}

/// A controller after the warm-up, and the recorded inputs and commands that follow it.
struct Recording {
    start: Controller,
    inputs: Vec<StepInput>,
    commands: Vec<f64>,
}

/// Records a closed loop in `mode` after a warm-up in that mode, or, with `warmup_a`, in open
/// loop at that current (to hand over to the controller mid-transformation).
fn record(
    settings: ControllerSettings,
    mode: Mode,
    warmup_a: Option<f64>,
    seed: u64,
    phase: f64,
) -> Recording {
    let model = ModelFile::from_npm(ThermalParams::thesis(), &example_npm());
    let mut c = Controller::new(&model, settings).expect("valid controller");
    c.set_mode(if warmup_a.is_some() {
        Mode::OpenLoop
    } else {
        mode
    });
    let mut wire = ExampleWire::new(1.1, 4e-4, seed);
    let mut u = 0.0;
    for k in 0..WARMUP_STEPS {
        let x = StepInput {
            preview: Preview::NONE,
            open_loop_a: warmup_a.unwrap_or(0.0),
            latency_s: f64::NAN,
            ..input(wire.step(u, TS), setpoint(k, phase))
        };
        u = c.step(&x).command_a;
    }
    c.set_mode(mode);
    let start = c.clone();
    let mut inputs = Vec::with_capacity(RECORD_STEPS);
    let mut commands = Vec::with_capacity(RECORD_STEPS);
    for k in WARMUP_STEPS..WARMUP_STEPS + RECORD_STEPS {
        let x = input(wire.step(u, TS), setpoint(k, phase));
        u = c.step(&x).command_a;
        inputs.push(x);
        commands.push(u);
    }
    Recording {
        start,
        inputs,
        commands,
    }
}

/// What the recorded steps did, printed beside the timings so the state is on record.
fn summary(name: &str, r: &Recording) {
    let mut c = r.start.clone();
    let outs: Vec<StepOutput> = r.inputs.iter().map(|x| c.step(x)).collect();
    let replayed = outs
        .iter()
        .zip(&r.commands)
        .all(|(o, u)| o.command_a.to_bits() == u.to_bits());
    assert!(
        replayed,
        "{name}: the replay is not the recorded closed loop"
    );
    let n = outs.len() as f64;
    let count = |f: &dyn Fn(&StepOutput) -> bool| outs.iter().filter(|o| f(o)).count();
    let iters: u32 = outs.iter().map(|o| o.mpc_iterations).sum();
    let t_mean = outs.iter().map(|o| o.temperature_c).sum::<f64>() / n;
    let rms = (r
        .inputs
        .iter()
        .map(|x| (x.strain - x.setpoint).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    eprintln!(
        "{name}: {} steps, EKF updated {} / skipped {} / rejected {}, model resets {}, \
         faults {}, mean MPC iterations {:.2}, mean temperature {t_mean:.1} C, \
         tracking RMS {rms:.2e} strain",
        outs.len(),
        count(&|o| o.ekf_status == 0),
        count(&|o| o.ekf_status == 1),
        count(&|o| o.ekf_status == 2),
        count(&|o| o.model_reset),
        count(&|o| o.fault != Fault::None),
        f64::from(iters) / n,
    );
}

/// Replays recordings through a set of controllers; restores them (untimed) at the end.
struct Replay {
    starts: Vec<Controller>,
    ctrls: Vec<Controller>,
    /// `inputs[k][i]`: step `k` of actuator `i`.
    inputs: Vec<Vec<StepInput>>,
    outs: Vec<StepOutput>,
    k: usize,
}

impl Replay {
    fn new(recs: &[Recording]) -> Self {
        let starts: Vec<Controller> = recs.iter().map(|r| r.start.clone()).collect();
        let inputs = (0..RECORD_STEPS)
            .map(|k| recs.iter().map(|r| r.inputs[k]).collect())
            .collect();
        let mut probe = starts[0].clone();
        let outs = vec![probe.step(&recs[0].inputs[0]); recs.len()];
        Self {
            ctrls: starts.clone(),
            starts,
            inputs,
            outs,
            k: 0,
        }
    }

    fn restore_if_done(&mut self) {
        if self.k == self.inputs.len() {
            for (c, s) in self.ctrls.iter_mut().zip(&self.starts) {
                c.clone_from(s);
            }
            self.k = 0;
        }
    }

    /// `iters` single steps of actuator 0; the time spent in them.
    fn single(&mut self, iters: u64) -> Duration {
        let mut total = Duration::ZERO;
        let mut left = iters as usize;
        while left > 0 {
            self.restore_if_done();
            let n = left.min(self.inputs.len() - self.k);
            let c = &mut self.ctrls[0];
            let xs = &self.inputs[self.k..self.k + n];
            let t0 = Instant::now();
            for x in xs {
                black_box(c.step(black_box(&x[0])));
            }
            total += t0.elapsed();
            self.k += n;
            left -= n;
        }
        total
    }

    /// `iters` batch steps of every actuator; the time spent in them.
    fn batch(&mut self, iters: u64) -> Duration {
        let mut total = Duration::ZERO;
        let mut left = iters as usize;
        while left > 0 {
            self.restore_if_done();
            let n = left.min(self.inputs.len() - self.k);
            let t0 = Instant::now();
            for xs in &self.inputs[self.k..self.k + n] {
                step_batch(&mut self.ctrls, black_box(xs), &mut self.outs)
                    .expect("one input and one output per controller");
                black_box(&self.outs);
            }
            total += t0.elapsed();
            self.k += n;
            left -= n;
        }
        total
    }
}

fn bench_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("control_step");
    // The thesis's MPC settings barely move the current (SI units, mu0 = 10), so from a cold
    // start the wire stays below A_s, where dy/dT = 0; `thesis_mpc_hot` hands over to the MPC
    // after 10 s at 0.42 A, inside the transformation.
    let cases = [
        ("thesis_mpc", ControllerSettings::thesis(), Mode::Mpc, None),
        (
            "thesis_mpc_hot",
            ControllerSettings::thesis(),
            Mode::Mpc,
            Some(0.42),
        ),
        (
            "default_mpc",
            ControllerSettings::default(),
            Mode::Mpc,
            None,
        ),
        (
            "default_pid",
            ControllerSettings::default(),
            Mode::Pid,
            None,
        ),
        (
            "default_open_loop",
            ControllerSettings::default(),
            Mode::OpenLoop,
            None,
        ),
    ];
    for (name, settings, mode, warmup_a) in cases {
        let rec = record(settings, mode, warmup_a, 1, 0.0);
        summary(name, &rec);
        let mut replay = Replay::new(std::slice::from_ref(&rec));
        g.bench_function(name, |b| b.iter_custom(|iters| replay.single(iters)));
    }
    g.finish();
}

fn bench_batch(c: &mut Criterion) {
    for (preset, settings) in [
        ("default", ControllerSettings::default()),
        ("thesis", ControllerSettings::thesis()),
    ] {
        // One recording per actuator: its own noise and its own setpoint phase.
        let recs: Vec<Recording> = (0..64)
            .map(|i| record(settings, Mode::Mpc, None, 100 + i as u64, 0.1 * i as f64))
            .collect();
        let mut g = c.benchmark_group(format!("step_batch_{preset}"));
        for n in [1usize, 4, 16, 64] {
            let mut replay = Replay::new(&recs[..n]);
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter_custom(|iters| replay.batch(iters))
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench_step, bench_batch);
criterion_main!(benches);
