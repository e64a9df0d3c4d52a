use super::controller::*;
use super::settings::*;
use super::tuning::*;
use crate::preisach::tests::synthetic;
use crate::thermal::ThermalParams;
use proptest::prelude::*;

/// The synthetic wire's strain response to a current step `u0 -> u0 + du`, after settling
/// at `u0` from cold along the major heating curve; `y[0]` is the value before the step.
fn step_response(u0: f64, du: f64, seconds: f64) -> Vec<f64> {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let ts = 0.03;
    let mut t = th.steady_state(0.15, 2.0);
    let mut mem = npm.init(t);
    let mut y = npm.step(&mut mem, t);
    for _ in 0..(120.0 / ts) as usize {
        t = th.step(t, u0, 2.0, ts);
        y = npm.step(&mut mem, t);
    }
    let mut out = vec![y];
    for _ in 0..(seconds / ts) as usize {
        t = th.step(t, u0 + du, 2.0, ts);
        out.push(npm.step(&mut mem, t));
    }
    out
}

#[test]
fn defaults_are_the_tuning_rule() {
    let y = step_response(0.37, 0.02, 40.0);
    let m = fit_fopdt(0.03, &y, 0.02).unwrap();
    let s = PidSettings::from_step_response(m.gain, m.tau, m.dead_time, 0.03, 0.15, 0.5).unwrap();
    let d = PidSettings::default();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * a.abs().max(b.abs());
    assert!(
        close(s.kp, d.kp) && close(s.ti, d.ti) && close(s.td, d.td) && close(s.tt, d.tt),
        "fit {m:?} -> {s:?}"
    );
    assert!(d.kp < 0.0, "the wire contracts when heated");
}

#[test]
fn fit_fopdt_recovers_a_known_model() {
    // Exact FOPDT response sampled at 10 ms: K = 2, tau = 3 s, theta = 0.5 s.
    let ts = 0.01;
    let y: Vec<f64> = (0..3000)
        .map(|k| {
            let t = k as f64 * ts;
            if t <= 0.5 {
                1.0
            } else {
                1.0 + 2.0 * 0.1 * (1.0 - (-(t - 0.5) / 3.0).exp())
            }
        })
        .collect();
    let m = fit_fopdt(ts, &y, 0.1).unwrap();
    // The last sample is at 6 time constants (99.8 %), so the gain reads 0.25 % low.
    assert!((m.gain - 2.0).abs() < 0.01, "{m:?}");
    assert!(
        (m.tau - 3.0).abs() < 0.05 && (m.dead_time - 0.5).abs() < 0.05,
        "{m:?}"
    );
    assert!(fit_fopdt(ts, &[1.0, 1.0, 1.0], 0.1).is_err());
    assert!(fit_fopdt(ts, &[1.0, f64::NAN, 2.0], 0.1).is_err());
    assert!(fit_fopdt(0.0, &y, 0.1).is_err());
}

#[test]
fn imc_rule_matches_its_formulas() {
    let s = PidSettings::from_step_response(-0.5, 4.0, 1.0, 0.02, 0.1, 0.6).unwrap();
    let theta = 1.01;
    assert!((s.ti - (4.0 + theta / 2.0)).abs() < 1e-12);
    assert!((s.kp - s.ti / (-0.5 * (theta + theta / 2.0))).abs() < 1e-12);
    assert!((s.td - 4.0 * theta / (8.0 + theta)).abs() < 1e-12);
    assert!(PidSettings::from_step_response(0.0, 4.0, 1.0, 0.02, 0.1, 0.6).is_err());
    assert!(PidSettings::from_step_response(1.0, -4.0, 1.0, 0.02, 0.1, 0.6).is_err());
    assert!(PidSettings::from_step_response(1.0, 4.0, 1.0, 0.02, 0.6, 0.1).is_err());
}

#[test]
fn settings_validate_and_roundtrip() {
    let d = PidSettings::default();
    assert_eq!(
        PidSettings::from_json(&serde_json::to_string(&d).unwrap()).unwrap(),
        d
    );
    let e = PidSettings::from_json(r#"{"kp": 1, "zz": 2}"#).unwrap_err();
    assert!(e.to_string().contains("zz"), "{e}");
    for bad in [
        PidSettings { ti: 0.0, ..d },
        PidSettings { tt: f64::NAN, ..d },
        PidSettings { td: -1.0, ..d },
        PidSettings {
            kp: f64::INFINITY,
            ..d
        },
        PidSettings { u_min: 1.0, ..d },
    ] {
        assert!(Pid::new(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn bumpless_switch_in_outputs_the_present_current() {
    let mut pid = Pid::new(PidSettings::default()).unwrap();
    assert!(pid.bumpless(0.33, 0.02, 0.025, 0.0));
    let out = pid.step(0.02, 0.025, 0.0);
    assert!((out.u - 0.33).abs() < 1e-12, "{out:?}");
    // And with a feedforward term.
    assert!(pid.bumpless(0.3, 0.02, 0.021, 0.25));
    assert!((pid.step(0.02, 0.021, 0.25).u - 0.3).abs() < 1e-12);
    assert!(!pid.bumpless(f64::NAN, 0.02, 0.02, 0.0));
    assert_eq!(pid.integral(), 0.0);
}

#[test]
fn derivative_acts_on_the_measurement_only() {
    let s = PidSettings {
        ti: 1e6,
        ..PidSettings::default()
    };
    let mut a = Pid::new(s).unwrap();
    a.step(0.02, 0.02, 0.3);
    // A setpoint step moves the output by exactly kp * step (no derivative kick).
    let before = a.step(0.02, 0.02, 0.3).unclamped;
    let after = a.step(0.03, 0.02, 0.3).unclamped;
    let expect = s.kp * 0.01 + s.kp * s.ts / s.ti * 0.0;
    assert!(
        (after - before - expect).abs() < 1e-9,
        "{} vs {expect}",
        after - before
    );
    // A measurement step does kick, through the filter: first sample kp td / (tf + ts).
    let mut b = Pid::new(s).unwrap();
    b.step(0.02, 0.02, 0.3);
    let base = b.step(0.02, 0.02, 0.3).unclamped;
    let kick = b.step(0.02, 0.021, 0.3).unclamped - base;
    let tf = s.td / s.n_filter;
    let expect = -s.kp * 0.001 - s.kp * s.td * 0.001 / (tf + s.ts);
    assert!((kick - expect).abs() < 1e-9, "{kick} vs {expect}");
}

#[test]
fn anti_windup_recovers_quickly_after_saturation() {
    // Demand the impossible for 30 s (the plant output held at 0.03 while asking 0.0: the
    // output sits at u_max), then a reachable demand: the output must leave the bound
    // within a few tracking times, and the integrator stays bounded throughout.
    let s = PidSettings::default();
    let mut pid = Pid::new(s).unwrap();
    let mut no_aw = Pid::new(PidSettings { tt: 1e9, ..s }).unwrap();
    let n = (30.0 / s.ts) as usize;
    for _ in 0..n {
        assert_eq!(pid.step(0.0, 0.03, 0.0).u, s.u_max);
        no_aw.step(0.0, 0.03, 0.0);
        assert!(pid.integral().abs() < 2.0, "{}", pid.integral());
    }
    let leave = |p: &mut Pid| {
        (0..10_000)
            .position(|_| p.step(0.03, 0.03, 0.0).u < s.u_max)
            .map_or(f64::INFINITY, |k| k as f64 * s.ts)
    };
    let t_aw = leave(&mut pid);
    let t_no = leave(&mut no_aw);
    assert!(t_aw <= 3.0 * s.tt, "left saturation after {t_aw} s");
    assert!(
        t_no > 10.0 * t_aw.max(s.ts),
        "without anti-windup {t_no} s vs {t_aw} s"
    );
}

#[test]
fn pid_tracks_the_synthetic_wire_in_closed_loop() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mut pid = Pid::new(PidSettings::default()).unwrap();
    let ts = 0.03;
    let mut t = th.steady_state(0.15, 2.0);
    let mut mem = npm.init(t);
    let mut y = npm.step(&mut mem, t);
    let mut last = Vec::new();
    for (i, sp) in [0.03, 0.01, 0.025].into_iter().enumerate() {
        for k in 0..(20.0 / ts) as usize {
            let u = pid.step(sp, y, 0.0).u;
            assert!((0.15..=0.5).contains(&u));
            t = th.step(t, u, 2.0, ts);
            y = npm.step(&mut mem, t);
            if k == (20.0 / ts) as usize - 1 {
                last.push((i, y - sp));
            }
        }
    }
    for (i, e) in last {
        assert!(e.abs() < 1e-3, "step {i}: error {e}");
    }
}

proptest! {
    #[test]
    fn output_within_bounds_deterministic_and_nan_safe(
        kp in -1e3f64..1e3,
        ti in 1e-3f64..1e3,
        td in 0.0f64..10.0,
        tt in 1e-3f64..1e3,
        u_min in -1.0f64..1.0,
        span in 1e-3f64..2.0,
        seq in proptest::collection::vec(
            (prop_oneof![9 => -1.0f64..1.0, 1 => Just(f64::NAN)],
             prop_oneof![9 => -1.0f64..1.0, 1 => Just(f64::INFINITY)],
             prop_oneof![9 => -1.0f64..1.0, 1 => Just(f64::NAN)]), 1..80),
    ) {
        let s = PidSettings { kp, ti, td, n_filter: 10.0, tt, ts: 0.03, u_min, u_max: u_min + span };
        let mut a = Pid::new(s).unwrap();
        let mut b = a;
        for (sp, y, ff) in seq {
            let before = a;
            let oa = a.step(sp, y, ff);
            let ob = b.step(sp, y, ff);
            prop_assert!(oa.u >= s.u_min && oa.u <= s.u_max, "{:?}", oa);
            prop_assert_eq!(oa.u.to_bits(), ob.u.to_bits());
            if !(sp.is_finite() && y.is_finite() && ff.is_finite()) {
                prop_assert_eq!(oa.status, PidStatus::InvalidInput);
                prop_assert_eq!(oa.u, s.u_min);
                prop_assert_eq!(a, before);
            }
            prop_assert!(a.integral().is_finite());
        }
        let text = serde_json::to_string(&a).unwrap();
        let back: Pid = serde_json::from_str(&text).unwrap();
        prop_assert_eq!(back, a);
    }
}

/// Found by fuzzing (tests/fuzz_props.rs): finite samples and a finite step whose gain
/// overflows (a step of 2e-308), or a period of f64::MAX, gave `Ok` with an infinite gain or
/// time constant.
#[test]
fn fit_fopdt_refuses_a_gain_that_is_not_finite() {
    let e = fit_fopdt(1e-308, &[f64::MAX, f64::MAX, 0.0], 2.2250738585072014e-308).unwrap_err();
    assert!(e.to_string().contains("not a finite number"), "{e}");
    assert!(fit_fopdt(0.1, &[-f64::MAX, 0.0, f64::MAX], 1.0).is_err());
    let y = [f64::MAX, f64::MAX, 2.2250738585072014e-308];
    let e = fit_fopdt(f64::MAX, &y, f64::MAX).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}
