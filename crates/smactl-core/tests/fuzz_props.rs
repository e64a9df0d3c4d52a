//! Fuzzing the core's public functions with proptest (issue 17, fuzz/README.md): every function
//! that takes numbers or text from outside returns an error or a finite (or documented) result,
//! and never panics, whatever it is given.
//!
//! Inputs: JSON documents of the core's own settings, model file and controller snapshot (their
//! keys from serialising the defaults), mutated (`mutate`: a value replaced by a hostile one, a
//! key removed or added) and then damaged as text; and any `f64` (NaN, infinities, subnormals,
//! `f64::MAX`) for every numeric argument of the hot path.
//!
//! Case counts: each property's default keeps `cargo test` quick; `PROPTEST_CASES=N` runs every
//! property N times (the runs by hand: `PROPTEST_CASES=1000000 cargo test --release -p
//! smactl-core --test fuzz_props`).

use proptest::prelude::*;
use proptest::test_runner::Config;
use serde_json::{json, Value};
use smactl_core::classical::ClassicalPreisach;
use smactl_core::controller::{
    step_batch, Controller, ControllerSettings, Fault, Mode, Preview, StepInput, StepOutput,
};
use smactl_core::ekf::{Anpm, EkfSettings};
use smactl_core::mlp::{self, Weights};
use smactl_core::model::ModelFile;
use smactl_core::mpc::{Mpc, MpcInput, MpcSettings};
use smactl_core::pid::{fit_fopdt, Pid, PidSettings};
use smactl_core::preisach::{example_npm, CurveTable, Npm, MEMORY_CAPACITY};
use smactl_core::thermal::ThermalParams;

/// `PROPTEST_CASES` if set, else `default`.
fn cases(default: u32) -> Config {
    let n = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    Config {
        cases: n,
        failure_persistence: None,
        ..Config::default()
    }
}

// -- inputs ------------------------------------------------------------------------------------

/// Any f64, weighted to the edges.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => proptest::num::f64::ANY,
        2 => -200.0f64..200.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(0.0),
        1 => Just(-0.0),
    ]
}

/// A hostile JSON value of any type (a NaN becomes null: JSON has none).
fn weird() -> impl Strategy<Value = Value> {
    let num = |x: f64| serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number);
    prop_oneof![
        4 => any_f64().prop_map(num),
        2 => (0.0f64..200.0).prop_map(num),
        1 => (0u64..200).prop_map(|x| json!(x)),
        1 => Just(json!(u64::MAX)),
        1 => Just(json!(i64::MIN)),
        1 => Just(json!(-1)),
        1 => any::<bool>().prop_map(Value::Bool),
        1 => Just(Value::Null),
        1 => "[a-z_]{0,12}".prop_map(Value::String),
        1 => Just(json!([])),
        1 => Just(json!({})),
        1 => Just(json!([1.0, 2.0, 3.0])),
        1 => Just(json!({"x": 1})),
    ]
}

/// One edit of a document: (which path, what to do, the new value, a new key).
type Edit = (usize, u8, Value, String);

fn edits(max: usize) -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec((any::<usize>(), 0u8..6, weird(), "(bogus|x|)"), 1..=max)
}

/// Byte edits of a text: (where, what, a byte).
type ByteEdit = (usize, u8, u8);

fn byte_edits() -> impl Strategy<Value = Vec<ByteEdit>> {
    proptest::collection::vec((any::<usize>(), 0u8..5, any::<u8>()), 0..4)
}

fn paths(v: &Value, prefix: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    out.push(prefix.clone());
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                prefix.push(Seg::Key(k.clone()));
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate().take(4) {
                prefix.push(Seg::Index(i));
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

fn at<'a>(v: &'a mut Value, path: &[Seg]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, s| match s {
        Seg::Key(k) => v.get_mut(k.as_str()),
        Seg::Index(i) => v.get_mut(*i),
    })
}

/// `doc` with `edits` applied: a value replaced (most often), removed, a key added beside it,
/// or an array element duplicated.
fn mutate(mut doc: Value, edits: &[Edit]) -> Value {
    for (which, op, value, key) in edits {
        let mut all = Vec::new();
        paths(&doc, &mut Vec::new(), &mut all);
        let path = &all[which % all.len()];
        let Some((last, parent_path)) = path.split_last() else {
            continue;
        };
        let Some(parent) = at(&mut doc, parent_path) else {
            continue;
        };
        match (op, parent, last) {
            (0..=2, p, s) => {
                if let Some(slot) = at(p, std::slice::from_ref(s)) {
                    *slot = value.clone();
                }
            }
            (3, Value::Object(m), Seg::Key(k)) => {
                m.remove(k);
            }
            (3, Value::Array(a), Seg::Index(i)) => {
                a.remove(*i);
            }
            (4, Value::Object(m), _) => {
                m.insert(key.clone(), value.clone());
            }
            (_, Value::Array(a), Seg::Index(i)) => {
                let x = a[*i].clone();
                a.insert(*i, x);
            }
            _ => {}
        }
    }
    doc
}

/// `text` with byte edits: a flipped bit, an inserted or deleted byte, a cut, a number too
/// large for f64 or u64.
fn damage(text: &str, edits: &[ByteEdit]) -> String {
    let mut b = text.as_bytes().to_vec();
    for &(pos, op, byte) in edits {
        if b.is_empty() {
            break;
        }
        let i = pos % b.len();
        match op {
            0 => b[i] ^= 1 << (byte % 8),
            1 => b.insert(i, byte),
            2 => {
                b.remove(i);
            }
            3 => b.truncate(i),
            _ => {
                let lit: &[u8] =
                    [&b"1e999"[..], b"18446744073709551616", b"-1e400"][byte as usize % 3];
                b.splice(i..i, lit.iter().copied());
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

fn model() -> ModelFile {
    ModelFile::from_npm(ThermalParams::thesis(), &example_npm())
}

fn doc<T: serde::Serialize>(x: &T) -> Value {
    serde_json::to_value(x).unwrap()
}

/// A plausible sample: a strain near the wire's, a setpoint, the thesis's resistance; every
/// third a camera's, 1.5 periods late (so a snapshot holds the latency history).
fn plausible(k: usize) -> StepInput {
    StepInput {
        strain: 0.01 + 0.002 * (k % 7) as f64,
        setpoint: 0.02,
        preview: Preview::NONE,
        resistance_ohm: 2.0,
        valid: true,
        open_loop_a: 0.3,
        latency_s: if k % 3 == 2 { 0.045 } else { f64::NAN },
    }
}

/// The step's safety contract: a finite command, zero on a fault, never above `u_max_a` nor
/// above a current cap in force (the ramp after a clear, which may be below `u_min_a`), and
/// otherwise at least `u_min_a` while closed-loop control runs.
fn assert_safe(c: &Controller, out: &StepOutput) -> Result<(), TestCaseError> {
    let s = c.settings();
    let u = out.command_a;
    let cap = c.current_cap(); // NaN: none
    prop_assert!(
        u.is_finite() && (0.0..=s.u_max_a).contains(&u) && (cap.is_nan() || u <= cap),
        "command {u} (cap {cap}) {out:?}"
    );
    if out.fault != Fault::None {
        prop_assert_eq!(u, 0.0);
    } else if c.mode() != Mode::OpenLoop && (cap.is_nan() || cap >= s.u_min_a) {
        prop_assert!(u >= s.u_min_a, "command {u} below u_min_a {}", s.u_min_a);
    }
    prop_assert!(c.temperature().is_finite());
    Ok(())
}

fn drive(c: &mut Controller, steps: usize) -> Result<(), TestCaseError> {
    for k in 0..steps {
        let out = c.step(&plausible(k));
        assert_safe(c, &out)?;
    }
    Ok(())
}

// -- settings and model files -----------------------------------------------------------------

proptest! {
    #![proptest_config(cases(64))]

    /// A patch of the controller settings (any key of the default's, any value): refused, or
    /// valid settings that build a controller which steps safely. The MPC's and the PID's own
    /// `from_json` likewise.
    #[test]
    fn settings_json_is_refused_or_safe(e in edits(4), b in byte_edits(), thesis in any::<bool>()) {
        let preset = if thesis { ControllerSettings::thesis() } else { ControllerSettings::default() };
        let text = damage(&mutate(doc(&preset), &e).to_string(), &b);
        if let Ok(s) = ControllerSettings::from_json_over(&preset, &text) {
            prop_assert!(s.u_min_a >= 0.0 && s.u_min_a < s.u_max_a && s.u_max_a.is_finite());
            let mut c = Controller::new(&model(), s).expect("validated settings build");
            drive(&mut c, 3)?;
        }
        let mpc = damage(&mutate(doc(&MpcSettings::default()), &e).to_string(), &b);
        if let Ok(s) = MpcSettings::from_json(&mpc) {
            prop_assert!(Mpc::new(s).is_ok());
        }
        let pid = damage(&mutate(doc(&PidSettings::default()), &e).to_string(), &b);
        if let Ok(s) = PidSettings::from_json(&pid) {
            prop_assert!(Pid::new(s).is_ok());
        }
    }

    /// Any text at all: every parser of the core returns Ok or Err.
    #[test]
    fn any_text_is_parsed_or_refused(text in "\\PC{0,200}") {
        let _ = ControllerSettings::from_json_over(&ControllerSettings::default(), &text);
        let _ = MpcSettings::from_json(&text);
        let _ = PidSettings::from_json(&text);
        let _ = ModelFile::from_json(&text);
        let _ = serde_json::from_str::<Controller>(&text);
        let _ = serde_json::from_str::<ThermalParams>(&text);
        let _ = serde_json::from_str::<EkfSettings>(&text);
        let _ = ControllerSettings::preset(&text);
        let _ = Mode::parse(&text);
    }
}

proptest! {
    #![proptest_config(cases(32))]

    /// A mutated model file: refused, or a model whose NPM builds and whose controller (if the
    /// core accepts it) steps safely.
    #[test]
    fn model_json_is_refused_or_safe(e in edits(4), b in byte_edits()) {
        let text = damage(&mutate(doc(&model()), &e).to_string(), &b);
        if let Ok(m) = ModelFile::from_json(&text) {
            prop_assert!(m.to_npm().is_ok());
            prop_assert!(ModelFile::from_json(&m.to_json()).is_ok());
            if let Ok(mut c) = Controller::new(&m, ControllerSettings::default()) {
                drive(&mut c, 4)?;
            }
        }
    }

    /// A mutated controller snapshot (after a few steps): refused, or a controller that steps
    /// safely within its own limits.
    #[test]
    fn snapshot_json_is_refused_or_safe(e in edits(3), b in byte_edits(), mode in 0usize..3) {
        let mut c = Controller::new(&model(), ControllerSettings::default()).unwrap();
        c.set_mode([Mode::Mpc, Mode::Pid, Mode::OpenLoop][mode]);
        drive(&mut c, 5)?;
        let text = damage(&mutate(doc(&c), &e).to_string(), &b);
        if let Ok(mut back) = serde_json::from_str::<Controller>(&text) {
            drive(&mut back, 4)?;
        }
    }

    /// The whole step with any input (strain, setpoint, resistance, validity, open-loop current,
    /// preview, latency), in every mode: the safety contract holds at every step.
    #[test]
    fn step_with_any_input_is_safe(
        xs in proptest::collection::vec(
            (any_f64(), any_f64(), any_f64(), any::<bool>(), any_f64(),
             proptest::collection::vec(any_f64(), 0..40), any_f64()),
            1..24),
        mode in 0usize..3,
        thesis in any::<bool>(),
    ) {
        let s = if thesis { ControllerSettings::thesis() } else { ControllerSettings::default() };
        let mut c = Controller::new(&model(), s).unwrap();
        c.set_mode([Mode::Mpc, Mode::Pid, Mode::OpenLoop][mode]);
        for (strain, setpoint, r, valid, ol, preview, latency_s) in xs {
            let x = StepInput {
                strain,
                setpoint,
                preview: Preview::from_slice(&preview),
                resistance_ohm: r,
                valid,
                open_loop_a: ol,
                latency_s,
            };
            let out = c.step(&x);
            assert_safe(&c, &out)?;
        }
        let first = c.step(&plausible(0));
        let mut ctrls = vec![c.clone(), c];
        let mut outs = [first; 2];
        prop_assert!(step_batch(&mut ctrls, &[plausible(0)], &mut outs).is_err());
    }
}

// -- the parts: thermal, NPM, EKF, MPC, PID, classical, network ------------------------------

/// Thermal parameters near the thesis's (each scaled by 10^-3 .. 10^3): a physical wire.
fn physical_thermal() -> impl Strategy<Value = ThermalParams> {
    proptest::array::uniform8(-3.0f64..3.0).prop_map(|k| {
        let t = ThermalParams::thesis();
        let s = |i: usize| 10f64.powf(k[i]);
        ThermalParams {
            mass_g: t.mass_g * s(0),
            cp_j_per_g_k: t.cp_j_per_g_k * s(1),
            length_m: t.length_m * s(2),
            diameter_m: t.diameter_m * s(3),
            h0: t.h0 * s(4),
            h2: t.h2 * s(5),
            resistance_ohm: t.resistance_ohm * s(6),
            latent_heat_j_per_g: 5.0 * s(7),
            ..t
        }
    })
}

fn weights(bound: f64) -> impl Strategy<Value = Weights> {
    proptest::array::uniform7(-bound..bound).prop_map(Weights::from)
}

fn any_weights() -> impl Strategy<Value = Weights> {
    proptest::array::uniform7(any_f64()).prop_map(Weights::from)
}

proptest! {
    #![proptest_config(cases(128))]

    /// Thermal parameters from mutated JSON are valid or refused; any arguments never panic;
    /// the latent-heat factor stays in [1/(1+LATENT_GAIN_MAX), 1]; a physical wire with a
    /// physical current and temperature gives finite steps, steady states and currents.
    #[test]
    fn thermal_is_finite_on_a_physical_wire(
        e in edits(3),
        th in physical_thermal(),
        (t, u, r, ts) in (-50.0f64..400.0, 0.0f64..2.0, 0.01f64..100.0, 1e-4f64..1.0),
        xs in proptest::array::uniform4(any_f64()),
    ) {
        if let Ok(p) = serde_json::from_value::<ThermalParams>(mutate(doc(&ThermalParams::thesis()), &e)) {
            let _ = p.validate();
        }
        prop_assert!(th.validate().is_ok());
        let _ = (th.step(xs[0], xs[1], xs[2], xs[3]), th.step_partials(xs[0], xs[1], xs[2], xs[3]));
        let _ = (th.steady_state(xs[0], xs[1]), th.steady_current(xs[2], xs[3]));
        let f = th.latent_factor(xs[0], xs[1], xs[2]);
        prop_assert!((1.0 / 51.0..=1.0).contains(&f), "latent factor {}", f);
        prop_assert!(th.step(t, u, r, ts.min(1e-3)).is_finite());
        let (a, b, c) = th.step_partials(t, u, r, ts);
        prop_assert!(a.is_finite() && b.is_finite() && c.is_finite());
        let ss = th.steady_state(u, r);
        prop_assert!(ss.is_finite() && ss >= th.ambient_c - 1e-9, "steady state {}", ss);
        let i = th.steady_current(t, r);
        prop_assert!(i.is_finite() && i >= 0.0);
    }

    /// NPM tables from any levels and weights: refused or a model that steps any temperature
    /// without panicking, its memory bounded, its output finite for finite temperatures.
    #[test]
    fn npm_from_any_tables_steps_without_panic(
        levels in proptest::collection::vec(any_f64(), 0..16),
        ws in proptest::collection::vec(any_weights(), 0..16),
        good in proptest::collection::vec(weights(1e3), 2..16),
        eps in any_f64(),
        temps in proptest::collection::vec(any_f64(), 1..80),
    ) {
        let _ = CurveTable::new("foa", levels.clone(), ws);
        let n = good.len();
        let lv: Vec<f64> = (0..n).map(|i| 20.0 + 10.0 * i as f64).collect();
        let (Ok(foa), Ok(fod)) = (CurveTable::new("foa", lv.clone(), good.clone()), CurveTable::new("fod", lv, good)) else {
            return Err(TestCaseError::fail("valid tables refused"));
        };
        let Ok(npm) = Npm::new(foa, fod, eps.abs().min(5.0)) else {
            prop_assert!(!eps.is_finite());
            return Ok(());
        };
        let mut m = npm.init(temps[0]);
        for t in &temps {
            let y = npm.step(&mut m, *t);
            prop_assert!(!t.is_finite() || y.is_finite(), "output {} at {}", y, t);
            prop_assert!(m.extrema().len() <= MEMORY_CAPACITY);
        }
    }

    /// The EKF with settings from mutated JSON: refused, or a filter whose state stays finite
    /// whatever temperature and measurement it is given.
    #[test]
    fn ekf_with_any_settings_and_input_stays_finite(
        e in edits(3),
        seq in proptest::collection::vec((any_f64(), any_f64()), 1..40),
    ) {
        let npm = example_npm();
        let Ok(s) = serde_json::from_value::<EkfSettings>(mutate(doc(&EkfSettings::default()), &e)) else {
            return Ok(());
        };
        let Ok(mut a) = Anpm::new(npm.clone(), s) else { return Ok(()) };
        let mut m = npm.init(25.0);
        for (t, y) in seq {
            let (yp, _) = a.step(&mut m, t, y);
            prop_assert!(!t.is_finite() || yp.is_finite(), "prediction {} at {}", yp, t);
            prop_assert!(a.p().iter().all(|v| v.is_finite()));
        }
    }

    /// The PID from mutated settings: refused, or an output within its bounds for any input;
    /// `fit_fopdt` on any response: refused or finite.
    #[test]
    fn pid_and_its_tuning_take_any_input(
        e in edits(3),
        seq in proptest::collection::vec((any_f64(), any_f64(), any_f64()), 1..30),
        ts in any_f64(),
        du in any_f64(),
        y in proptest::collection::vec(any_f64(), 0..30),
    ) {
        if let Ok(s) = serde_json::from_value::<PidSettings>(mutate(doc(&PidSettings::default()), &e)) {
            if let Ok(mut p) = Pid::new(s) {
                for (sp, yy, ff) in &seq {
                    let out = p.step(*sp, *yy, *ff);
                    prop_assert!(out.u.is_finite() && s.u_min <= out.u && out.u <= s.u_max);
                    p.bumpless(*ff, *sp, *yy, 0.0);
                }
            }
        }
        if let Ok(f) = fit_fopdt(ts, &y, du) {
            prop_assert!(f.gain.is_finite() && f.tau.is_finite() && f.dead_time.is_finite());
        }
    }

    /// The classical Preisach model from any table: refused, or steps any input without panic,
    /// finite for finite inputs (NaN in, NaN out, as documented).
    #[test]
    fn classical_from_any_table_steps_without_panic(
        levels in proptest::collection::vec(any_f64(), 0..8),
        rows in proptest::collection::vec(proptest::collection::vec(any_f64(), 0..8), 0..8),
        t0 in any_f64(),
        temps in proptest::collection::vec(any_f64(), 1..40),
    ) {
        let Ok(model) = ClassicalPreisach::new(levels, rows) else { return Ok(()) };
        let Ok(mut st) = model.init_state(t0) else { return Ok(()) };
        for t in temps {
            let y = model.step(&mut st, t);
            prop_assert!(t.is_nan() || y.is_finite(), "output {} at {}", y, t);
        }
    }

    /// The FOR-curve network: any weights and temperature never panic; bounded weights and a
    /// finite temperature give a finite value and slope.
    #[test]
    fn mlp_is_finite_for_finite_weights(w in any_weights(), wb in weights(1e6), t in any_f64()) {
        let _ = (mlp::value(&w, t), mlp::slope(&w, t), mlp::eval(&w, t));
        if t.is_finite() {
            let e = mlp::eval(&wb, t);
            prop_assert!(e.y.is_finite() && e.dy_dt.is_finite());
        }
    }
}

proptest! {
    #![proptest_config(cases(48))]

    /// The MPC with settings from mutated JSON and any input: a current within the box, never
    /// more iterations than allowed, u_min on a fault.
    #[test]
    fn mpc_with_any_settings_and_input_stays_in_the_box(
        e in edits(3),
        hist in proptest::collection::vec(20.0f64..140.0, 1..10),
        (t, u_prev, r, bias, t_hold) in (any_f64(), any_f64(), any_f64(), any_f64(), any_f64()),
        sp in proptest::collection::vec(any_f64(), 0..40),
    ) {
        let base = doc(&MpcSettings::default());
        let Ok(s) = serde_json::from_value::<MpcSettings>(mutate(base, &e)) else { return Ok(()) };
        let Ok(mpc) = Mpc::new(MpcSettings { n2: s.n2.min(200), ..s }) else { return Ok(()) };
        let s = *mpc.settings();
        let npm = example_npm();
        let mut mem = npm.init(hist[0]);
        for x in &hist {
            npm.step(&mut mem, *x);
        }
        let x = MpcInput { t, memory: &mem, u_prev, r, bias, setpoints: &sp, t_hold };
        let sol = mpc.solve(&npm, &ThermalParams::thesis(), &x);
        prop_assert!(sol.u >= s.u_min && sol.u <= s.u_max, "{:?}", sol);
        prop_assert!(sol.iterations <= s.max_iter);
        if sol.status.is_fault() {
            prop_assert_eq!(sol.u, s.u_min);
        }
    }
}

/// Found by the snapshot property: a snapshot whose settings break their own rules
/// (`u_max_a` below `u_min_a`, a NaN limit, a convection range below 1) was restored, and its
/// first step panicked in `f64::clamp`.
#[test]
fn a_snapshot_with_invalid_settings_is_refused() {
    let c = Controller::new(&model(), ControllerSettings::default()).unwrap();
    for (key, value) in [
        ("u_max_a", json!(0.1)),
        ("u_min_a", json!(-1.0)),
        ("temperature_limit_c", json!(null)),
        ("convection_range", json!(0.5)),
        ("bias_max", json!(-1.0)),
        ("temperature_step_max_c", json!(-1.0)),
    ] {
        let mut v = doc(&c);
        v["settings"][key] = value;
        let back = serde_json::from_str::<Controller>(&v.to_string());
        assert!(back.is_err(), "{key}: restored");
    }
    let mut v = doc(&c);
    v["pid"]["settings"]["u_max"] = json!(0.01);
    assert!(
        serde_json::from_str::<Controller>(&v.to_string()).is_err(),
        "pid.u_max"
    );
    let mut v = doc(&c);
    v["thermal"]["mass_g"] = json!(-1.0);
    assert!(
        serde_json::from_str::<Controller>(&v.to_string()).is_err(),
        "thermal"
    );
}

/// Found by the settings property at 1e6 cases (a run that never ended): an iteration count
/// from a settings file bounded nothing, so `mpc.max_iter` = 2^63 made one control step run for
/// hours (and `ekf.curve_dev_points` likewise every update). Both are refused now, in the
/// settings files and in a restored snapshot alike.
#[test]
fn an_iteration_count_cannot_make_a_step_unbounded() {
    let preset = ControllerSettings::default();
    for (section, key, value) in [
        ("mpc", "max_iter", json!(9_223_372_036_854_775_807_u64)),
        ("mpc", "max_iter", json!(101)),
        ("ekf", "curve_dev_points", json!(4_000_000_000_u32)),
        ("ekf", "curve_dev_points", json!(257)),
    ] {
        let mut v = doc(&preset);
        v[section][key] = value.clone();
        let err = ControllerSettings::from_json_over(&preset, &v.to_string())
            .expect_err(&format!("{section}.{key} = {value} accepted"));
        assert!(err.to_string().contains(key), "{err}");
        let c = Controller::new(&model(), preset).unwrap();
        let mut snap = doc(&c);
        snap["settings"][section][key] = value.clone();
        assert!(
            serde_json::from_str::<Controller>(&snap.to_string()).is_err(),
            "snapshot with {section}.{key} = {value} restored"
        );
    }
    let mut mpc = doc(&MpcSettings::default());
    mpc["max_iter"] = json!(100);
    assert!(
        MpcSettings::from_json(&mpc.to_string()).is_ok(),
        "the bound itself"
    );
}
