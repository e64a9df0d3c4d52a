//! Golden check: runs the plant, the EKF, the MPC, the PID, the trainer and the whole
//! controller step on fixed seeded scenarios through the public API, and prints every output
//! with each float as its f64 bits, so two builds can be diffed for bit identity.
//!
//! `cargo run -p smactl-core --release --example golden > golden.txt`

use smactl_core::controller::{Controller, ControllerSettings, Mode, Preview, StepInput};
use smactl_core::ekf::{Anpm, EkfSettings};
use smactl_core::example::ExampleWire;
use smactl_core::model::ModelFile;
use smactl_core::mpc::{Mpc, MpcInput, MpcSettings};
use smactl_core::pid::{Pid, PidSettings};
use smactl_core::plant::{Plant, PRESETS};
use smactl_core::preisach::example_npm;
use smactl_core::thermal::ThermalParams;
use smactl_core::train::{train_curve, TrainSettings};

const TS: f64 = 0.03;

/// `text` with every float literal (as `{:?}` prints them) replaced by its bits in hex.
fn bits(text: &str) -> String {
    let mut out = String::with_capacity(text.len() * 2);
    let mut tok = String::new();
    let flush = |tok: &mut String, out: &mut String| {
        let is_float =
            tok.contains('.') || tok.contains("e") || tok.contains("NaN") || tok.contains("inf");
        match tok.parse::<f64>() {
            Ok(v) if is_float => out.push_str(&format!("{:016x}", v.to_bits())),
            _ => out.push_str(tok),
        }
        tok.clear();
    };
    for ch in text.chars() {
        if ch.is_ascii_alphanumeric() || ch == '.' || ch == '-' || ch == '+' || ch == '_' {
            tok.push(ch);
        } else {
            flush(&mut tok, &mut out);
            out.push(ch);
        }
    }
    flush(&mut tok, &mut out);
    out
}

fn emit(tag: &str, k: usize, v: &impl std::fmt::Debug) {
    println!("{tag} {k} {}", bits(&format!("{v:?}")));
}

fn setpoint(k: usize) -> f64 {
    0.02 + 0.012 * (2.0 * std::f64::consts::PI * 0.05 * k as f64 * TS).sin()
}

fn plant() {
    for name in PRESETS {
        let mut p = Plant::preset(name, 7).expect("preset");
        for k in 0..300 {
            let u = if k < 150 {
                0.45
            } else {
                0.1 + 0.001 * k as f64
            };
            emit(&format!("plant/{name}"), k, &p.step(u, TS));
        }
        emit(&format!("plant/{name}/snapshot"), 0, &p.snapshot());
    }
}

fn ekf() {
    let th = ThermalParams::thesis();
    let npm = example_npm();
    for (name, settings) in [
        ("default", EkfSettings::default()),
        ("thesis", EkfSettings::thesis()),
    ] {
        let mut a = Anpm::new(npm.clone(), settings).expect("anpm");
        let mut wire = ExampleWire::new(1.1, 4e-4, 3);
        let mut mem = npm.init(th.ambient_c);
        let mut t = th.ambient_c;
        for k in 0..400 {
            let u = 0.3 + 0.2 * (0.01 * k as f64).sin();
            let y = wire.step(u, TS);
            t = th.step(t, u, th.resistance_ohm, TS);
            let (pred, rep) = a.step(&mut mem, t, y);
            emit(&format!("ekf/{name}"), k, &(pred, rep, a.p().trace()));
        }
        emit(
            &format!("ekf/{name}/state"),
            0,
            &serde_json::to_string(&a).expect("json"),
        );
    }
}

fn mpc() {
    let th = ThermalParams::thesis();
    let npm = example_npm();
    for (name, settings) in [
        ("default", MpcSettings::default()),
        ("thesis", MpcSettings::thesis()),
    ] {
        let m = Mpc::new(settings).expect("mpc");
        let mut mem = npm.init(th.ambient_c);
        let (mut t, mut u, mut t_hold) = (th.ambient_c, 0.0, f64::NAN);
        for k in 0..300 {
            t = th.step(t, u, th.resistance_ohm, TS);
            npm.step(&mut mem, t);
            let sp: Vec<f64> = (0..40).map(|j| setpoint(k + j)).collect();
            let x = MpcInput {
                t,
                memory: &mem,
                u_prev: u,
                r: th.resistance_ohm,
                bias: 0.0,
                setpoints: &sp,
                t_hold,
            };
            let s = m.solve(&npm, &th, &x);
            emit(&format!("mpc/{name}"), k, &s);
            u = s.u;
            t_hold = s.t_target;
        }
    }
}

fn pid() {
    let mut p = Pid::new(PidSettings::default()).expect("pid");
    let mut wire = ExampleWire::new(1.0, 2e-4, 5);
    let mut u = 0.0;
    for k in 0..400 {
        let y = wire.step(u, TS);
        let o = p.step(setpoint(k), y, 0.0);
        emit("pid", k, &o);
        u = o.u;
    }
}

fn train() {
    let npm = example_npm();
    let th = ThermalParams::thesis();
    let t: Vec<f64> = (0..120).map(|i| 30.0 + 0.7 * i as f64).collect();
    let mut mem = npm.init(th.ambient_c);
    let y: Vec<f64> = t.iter().map(|&ti| npm.step(&mut mem, ti)).collect();
    let r = train_curve(&t, &y, &TrainSettings::default()).expect("train");
    emit("train", 0, &r);
}

fn controller() {
    let model = ModelFile::from_npm(ThermalParams::thesis(), &example_npm());
    for (name, settings, mode) in [
        ("default_mpc", ControllerSettings::default(), Mode::Mpc),
        ("thesis_mpc", ControllerSettings::thesis(), Mode::Mpc),
        ("default_pid", ControllerSettings::default(), Mode::Pid),
        (
            "default_open_loop",
            ControllerSettings::default(),
            Mode::OpenLoop,
        ),
    ] {
        let mut c = Controller::new(&model, settings).expect("controller");
        c.set_mode(mode);
        let mut wire = ExampleWire::new(1.1, 4e-4, 1);
        let mut u = 0.0;
        for k in 0..400 {
            let x = StepInput {
                preview: Preview::NONE,
                strain: wire.step(u, TS),
                setpoint: setpoint(k),
                resistance_ohm: f64::NAN,
                valid: k % 97 != 50,
                open_loop_a: 0.35,
                latency_s: f64::NAN,
            };
            let o = c.step(&x);
            emit(&format!("controller/{name}"), k, &o);
            u = o.command_a;
        }
        emit(
            &format!("controller/{name}/state"),
            0,
            &serde_json::to_string(&c).expect("json"),
        );
    }
}

fn main() {
    plant();
    ekf();
    mpc();
    pid();
    train();
    controller();
}
