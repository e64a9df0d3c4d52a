use super::jacobian::monotone_envelope;
use super::*;
use crate::example::steep_npm;
use crate::example::tracking::{closed_loop, mismatched, sine, steps, Run, STEPS, STEP_S};
use crate::preisach::tests::synthetic;
use crate::preisach::{Memory, Npm};
use crate::thermal::ThermalParams;
use proptest::prelude::*;

#[test]
fn steep_one_is_the_synthetic_wire() {
    assert_eq!(steep_npm(1.0), synthetic());
}

// ---- closed-loop tests (debug build: a few seconds) ----

/// Final error and settling time (last sample outside +-5e-4) of each 10 s step segment.
fn segments(run: &Run) -> Vec<(f64, f64)> {
    let seg = (STEP_S / 0.03).round() as usize;
    run.err
        .chunks(seg)
        .filter(|c| c.len() == seg)
        .map(|c| {
            let settle = c
                .iter()
                .rposition(|e| e.abs() > 5e-4)
                .map_or(0.0, |k| (k + 1) as f64 * 0.03);
            (c[c.len() - 1], settle)
        })
        .collect()
}

#[test]
fn thesis_settings_stall_in_si_units() {
    // Taken literally (SI units, mu0 = 10, J'J ~ 1e-4) the LM steps are ~1e-5 A: the
    // current never leaves u_min and the wire never heats.
    let mpc = Mpc::new(MpcSettings::thesis()).unwrap();
    let run = closed_loop(
        &mpc,
        &synthetic(),
        &ThermalParams::thesis(),
        0.0,
        false,
        20.0,
        &steps,
    );
    let umax = run.u.iter().cloned().fold(f64::MIN, f64::max);
    assert!(umax < 0.15 + 1e-3, "thesis preset moved to {umax}");
    assert!(run.rms() > 0.009, "rms {}", run.rms());
}

#[test]
fn the_envelope_starts_at_the_present_output() {
    let d = |v: f64| UVec::repeat(v);
    // Contracting wire (dir -1): a first step that cools and loses strain is held at the
    // present output with no derivative, one that heats and loses strain is not.
    let mut env = Some((0.015, d(0.0), f64::NAN));
    let (y, dy) = monotone_envelope(&mut env, 0.011, d(3.0), -1.0, -1.0);
    assert_eq!((y, dy), (0.015, d(0.0)));
    let mut env = Some((0.015, d(0.0), f64::NAN));
    assert_eq!(
        monotone_envelope(&mut env, 0.011, d(3.0), 1.0, -1.0).0,
        0.011
    );
    // Off: the start changes nothing.
    let mut env = Some((0.015, d(0.0), f64::NAN));
    assert_eq!(
        monotone_envelope(&mut env, 0.011, d(3.0), -1.0, 0.0).0,
        0.011
    );
}

#[test]
fn a_wipe_out_jump_on_the_first_predicted_step_is_held() {
    // A model whose loops do not close: the FOD curves from 90 C up start rising 25 K
    // later than the others, so cooling out of a minor loop (60 -> 80 -> 60.02 C) inside
    // the outer cooling branch from 110 C drops back onto that flatter branch (2e-3).
    let mut npm = synthetic();
    for (l, w) in npm.fod.levels.iter().zip(npm.fod.weights.iter_mut()) {
        if *l >= 90.0 {
            w[2] = 0.3 * 40.0;
            w[3] = 0.2 * 35.0;
        }
    }
    let mut mem = npm.init(30.0);
    for t in [110.0, 60.0, 80.0, 60.02] {
        npm.step(&mut mem, t);
    }
    let y_here = npm.step(&mut { mem }, 60.02);
    let y_out = npm.step(&mut { mem }, 59.5);
    assert!(y_out < y_here - 1e-3, "no jump: {y_here} -> {y_out}");
    let th = ThermalParams::thesis();
    let settings = MpcSettings {
        n1: 1,
        terminal_weight: 0.0,
        ..MpcSettings::default()
    };
    let x = MpcInput {
        t: 60.02,
        memory: &mem,
        u_prev: 0.15,
        r: th.resistance_ohm,
        bias: 0.0,
        setpoints: &[0.03],
        t_hold: f64::NAN,
    };
    // At the lowest current the wire cools from the first predicted step on.
    let u = UVec::repeat(0.15);
    let strain_rows = |monotone: bool| {
        let mpc = Mpc::new(MpcSettings {
            monotone,
            ..settings
        })
        .unwrap();
        let mut rows = [(0.0, UVec::zeros()); 16];
        mpc.residuals(&npm, &th, &x, &u, f64::NAN, &mut rows);
        rows[..settings.n2].to_vec()
    };
    let held = strain_rows(true);
    let r_here = (0.03 - y_here) / settings.y_scale;
    assert!(
        held.iter()
            .all(|(r, dr)| (r - r_here).abs() < 1e-9 && dr.norm() == 0.0),
        "{held:?}"
    );
    // Without the envelope the first step already shows the jump.
    assert!(strain_rows(false)[0].0 > r_here + 1.0);
}

#[test]
fn monotone_envelope_holds_moves_against_the_direction() {
    let d = |v: f64| UVec::repeat(v);
    let mut env = None;
    // Contracting wire (dir -1), cooling (moved -1): strain may only rise.
    assert_eq!(
        monotone_envelope(&mut env, 0.010, d(1.0), -1.0, -1.0).0,
        0.010
    );
    assert_eq!(
        monotone_envelope(&mut env, 0.012, d(2.0), -1.0, -1.0).0,
        0.012
    );
    let (y, dy) = monotone_envelope(&mut env, 0.011, d(3.0), -1.0, -1.0);
    assert_eq!((y, dy), (0.012, d(2.0)), "a dip is held");
    assert_eq!(
        monotone_envelope(&mut env, 0.013, d(4.0), -1.0, -1.0).0,
        0.013
    );
    // A reversal (heating) restarts it; then falling is the allowed way.
    assert_eq!(
        monotone_envelope(&mut env, 0.009, d(5.0), 1.0, -1.0).0,
        0.009
    );
    assert_eq!(
        monotone_envelope(&mut env, 0.008, d(5.0), 1.0, -1.0).0,
        0.008
    );
    assert_eq!(
        monotone_envelope(&mut env, 0.0085, d(5.0), 1.0, -1.0).0,
        0.008
    );
    // Off (dir 0) or no temperature change: the model's value.
    assert_eq!(monotone_envelope(&mut env, 0.02, d(0.0), 1.0, 0.0).0, 0.02);
    assert_eq!(monotone_envelope(&mut env, 0.03, d(0.0), 0.0, -1.0).0, 0.03);
}

/// The synthetic model with a wrong-way bump on every FOD curve near 80 C: cooling from
/// above it first lowers the strain (what identified curves do where the wire lagged).
fn dipped() -> Npm {
    let mut npm = synthetic();
    for w in npm.fod.weights.iter_mut() {
        w[1] = -0.5;
        w[3] = 0.5 * 80.0;
        w[5] = -0.004;
    }
    npm
}

/// The costed predicted strains of a cooling prediction at `u_min` from 84 C.
fn cooling_prediction(monotone: bool) -> Vec<f64> {
    let s = MpcSettings {
        n1: 1,
        n2: 60,
        nu: 1,
        u_min: 0.0,
        terminal_weight: 0.0,
        monotone,
        ..MpcSettings::default()
    };
    let mpc = Mpc::new(s).unwrap();
    let npm = dipped();
    let mut mem = npm.init(30.0);
    npm.step(&mut mem, 110.0);
    npm.step(&mut mem, 84.0);
    let sp = [0.02];
    let x = MpcInput {
        t: 84.0,
        memory: &mem,
        u_prev: 0.0,
        r: 2.0,
        bias: 0.0,
        setpoints: &sp,
        t_hold: f64::NAN,
    };
    let mut out = vec![(0.0, UVec::zeros()); mpc.n_residuals()];
    let n = mpc.residuals(
        &npm,
        &ThermalParams::thesis(),
        &x,
        &UVec::zeros(),
        0.0,
        &mut out,
    );
    out[..s.n2]
        .iter()
        .take(n)
        .map(|(r, _)| 0.02 - r * s.y_scale)
        .collect()
}

#[test]
fn monotone_prediction_never_moves_against_the_wire() {
    assert_eq!(dipped().major_direction(), -1.0);
    let falls = |y: &[f64]| y.windows(2).any(|w| w[1] < w[0] - 1e-15);
    let raw = cooling_prediction(false);
    assert!(falls(&raw), "the dipped model must dip: {raw:?}");
    let held = cooling_prediction(true);
    assert!(!falls(&held), "{held:?}");
    // Past the dip the model's own (rising) values come back.
    assert_eq!(held.last(), raw.last());
}

#[test]
fn default_tracks_steps_up_and_down_across_the_range() {
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    for k in [1.0, 2.0] {
        let run = closed_loop(
            &mpc,
            &steep_npm(k),
            &ThermalParams::thesis(),
            0.0,
            false,
            80.0,
            &steps,
        );
        for (i, (end, settle)) in segments(&run).into_iter().enumerate() {
            assert!(
                end.abs() < 1e-4,
                "wire {k}, step {i} to {}: final error {end}",
                STEPS[i]
            );
            assert!(
                settle < 8.5,
                "wire {k}, step {i} to {}: settles in {settle} s",
                STEPS[i]
            );
        }
        assert!(run.u.iter().all(|u| (0.15..=0.5).contains(u)));
    }
}

#[test]
fn default_is_offset_free_with_mismatched_thermal_model_and_bias() {
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let run = closed_loop(&mpc, &synthetic(), &mismatched(), 0.2, false, 80.0, &steps);
    for (i, (end, _)) in segments(&run).into_iter().enumerate() {
        assert!(
            end.abs() < 2e-4,
            "step {i} to {}: final error {end}",
            STEPS[i]
        );
    }
    // Without the bias the same loop keeps a steady-state error somewhere.
    let raw = closed_loop(&mpc, &synthetic(), &mismatched(), 0.0, false, 80.0, &steps);
    let worst = segments(&raw).iter().map(|s| s.0.abs()).fold(0.0, f64::max);
    assert!(worst > 1e-3, "no offset without bias? {worst}");
    // On the steep wire a 4 K temperature error spans the whole transformation and one
    // step limit-cycles (docs/mpc.md); the run as a whole still tracks.
    let steep_run = closed_loop(
        &mpc,
        &steep_npm(2.0),
        &mismatched(),
        0.2,
        false,
        80.0,
        &steps,
    );
    let seg = (STEP_S / 0.03).round() as usize;
    assert!(
        steep_run.rms_settled(seg) < 1e-3,
        "{}",
        steep_run.rms_settled(seg)
    );
}

#[test]
fn default_tracks_a_sine_better_than_the_thesis_preset() {
    let from = (20.0 / 0.03) as usize;
    let d = Mpc::new(MpcSettings::default()).unwrap();
    let t = Mpc::new(MpcSettings::thesis()).unwrap();
    let npm = synthetic();
    let exact = ThermalParams::thesis();
    let rd = closed_loop(&d, &npm, &exact, 0.0, false, 60.0, &sine).rms_from(from);
    let rp = closed_loop(&d, &npm, &exact, 0.0, true, 60.0, &sine).rms_from(from);
    let rm = closed_loop(&d, &npm, &mismatched(), 0.2, false, 60.0, &sine).rms_from(from);
    let rt = closed_loop(&t, &npm, &exact, 0.0, false, 60.0, &sine).rms_from(from);
    assert!(
        rd < 1e-3 && rp < 1e-3 && rm < 1.5e-3,
        "default {rd} preview {rp} mismatched {rm}"
    );
    assert!(rt > 10.0 * rd, "thesis {rt} default {rd}");
}

// ---- solver properties ----

#[test]
fn invalid_inputs_return_u_min_with_a_fault_status() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mem = npm.init(40.0);
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let ok = MpcInput {
        t: 40.0,
        memory: &mem,
        u_prev: 0.2,
        r: 2.0,
        bias: 0.0,
        setpoints: &[0.02],
        t_hold: f64::NAN,
    };
    assert!(!mpc.solve(&npm, &th, &ok).status.is_fault());
    let nan = f64::NAN;
    let sp_nan = [nan];
    let cases = [
        MpcInput { t: nan, ..ok },
        MpcInput {
            t: f64::INFINITY,
            ..ok
        },
        MpcInput { u_prev: nan, ..ok },
        MpcInput { r: 0.0, ..ok },
        MpcInput { r: -1.0, ..ok },
        MpcInput { bias: nan, ..ok },
        MpcInput {
            setpoints: &[],
            t_hold: f64::NAN,
            ..ok
        },
        MpcInput {
            setpoints: &sp_nan,
            t_hold: f64::NAN,
            ..ok
        },
    ];
    for x in cases {
        let sol = mpc.solve(&npm, &th, &x);
        assert_eq!(sol.status, MpcStatus::InvalidInput, "{x:?}");
        assert_eq!(sol.u, 0.15);
        assert!(!sol.converged);
    }
    // A setpoint beyond the horizon is never used, so it may be anything.
    let mut long = [0.02; 40];
    long[39] = nan;
    let sol = mpc.solve(
        &npm,
        &th,
        &MpcInput {
            setpoints: &long,
            t_hold: f64::NAN,
            ..ok
        },
    );
    assert!(!sol.status.is_fault());
    // A resistance so large that the prediction overflows: a fault, not a panic.
    let sol = mpc.solve(&npm, &th, &MpcInput { r: 1e300, ..ok });
    assert!(sol.status.is_fault() && sol.u == 0.15, "{sol:?}");
}

#[test]
fn settings_validate_and_roundtrip() {
    for s in [MpcSettings::thesis(), MpcSettings::default()] {
        s.validate().unwrap();
        let text = serde_json::to_string(&s).unwrap();
        assert_eq!(MpcSettings::from_json(&text).unwrap(), s);
    }
    let bad = [
        MpcSettings {
            nu: 0,
            ..MpcSettings::default()
        },
        MpcSettings {
            nu: NU_MAX + 1,
            ..MpcSettings::default()
        },
        MpcSettings {
            n1: 4,
            n2: 3,
            ..MpcSettings::default()
        },
        MpcSettings {
            mu_factor: 1.0,
            ..MpcSettings::default()
        },
        MpcSettings {
            u_min: 0.5,
            u_max: 0.5,
            ..MpcSettings::default()
        },
        MpcSettings {
            y_scale: 0.0,
            ..MpcSettings::default()
        },
        MpcSettings {
            block: 0,
            ..MpcSettings::default()
        },
        MpcSettings {
            lambda: f64::NAN,
            ..MpcSettings::default()
        },
        MpcSettings {
            hold_band: -1e-4,
            ..MpcSettings::default()
        },
        MpcSettings {
            hold_band: f64::INFINITY,
            ..MpcSettings::default()
        },
    ];
    for s in bad {
        assert!(Mpc::new(s).is_err(), "{s:?}");
    }
    let e = MpcSettings::from_json(r#"{"n1": 2, "bogus": 1}"#).unwrap_err();
    assert!(e.to_string().contains("bogus"), "{e}");
    let mut v: serde_json::Value = serde_json::to_value(MpcSettings::default()).unwrap();
    v["damping"] = "fancy".into();
    let e = MpcSettings::from_json(&v.to_string()).unwrap_err();
    assert!(e.to_string().contains("damping"), "{e}");
}

/// [`Mpc::feedforward`] at temperature `t` for the held target `y` (no bias).
fn ff(mpc: &Mpc, npm: &Npm, th: &ThermalParams, mem: &Memory, t: f64, y: f64) -> (f64, f64) {
    let x = MpcInput {
        t,
        memory: mem,
        u_prev: 0.3,
        r: 2.0,
        bias: 0.0,
        setpoints: &[y],
        t_hold: f64::NAN,
    };
    mpc.feedforward(npm, th, &x)
}

#[test]
fn feedforward_inverts_the_active_branch() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    // Heating from cold: the target is on the major ascending curve.
    let mut mem = npm.init(31.0);
    npm.step(&mut mem, 40.0);
    let (t, u) = ff(&mpc, &npm, &th, &mem, 40.0, 0.02);
    let mut m = mem;
    assert!((npm.step(&mut m, t) - 0.02).abs() <= 1e-8, "T* = {t}");
    assert!((th.steady_state(u, 2.0) - t).abs() < 1e-6);
    // Hot, asking for more strain: the inverse is on the cooling branch from the peak,
    // far colder than the heating branch would say (the hysteresis gap).
    let mut hot = npm.init(31.0);
    npm.step(&mut hot, 120.0);
    let (tc, _) = ff(&mpc, &npm, &th, &hot, 120.0, 0.02);
    assert!(tc < t - 10.0, "cooling inverse {tc} vs heating {t}");
    let mut m = hot;
    assert!((npm.step(&mut m, tc) - 0.02).abs() <= 1e-8);
    // Out of reach: the nearer end of the reachable range.
    let (tl, ul) = ff(&mpc, &npm, &th, &mem, 40.0, -1.0);
    assert!((tl - th.steady_state(0.5, 2.0)).abs() < 1e-9 && ul == 0.5);
}

#[test]
fn the_inverse_is_the_nearest_root_on_the_way() {
    // Two roots (40 and 60) and both ends positive: a bracket of the ends sees none.
    let two = |t: f64| (t - 40.0) * (t - 60.0);
    let up = Mpc::invert(&two, (30.0, two(30.0)), 100.0).unwrap();
    let down = Mpc::invert(&two, (100.0, two(100.0)), 30.0).unwrap();
    assert!(
        (up - 40.0).abs() < 1e-3 && (down - 60.0).abs() < 1e-3,
        "{up} {down}"
    );
    // No root on the way: the far end, even where the model's output turns back.
    let none = |t: f64| (t - 52.0).powi(2) + 1.0;
    assert_eq!(Mpc::invert(&none, (30.0, none(30.0)), 100.0), Some(100.0));
    assert_eq!(Mpc::invert(&none, (30.0, none(30.0)), 30.0), Some(30.0));
    assert_eq!(Mpc::invert(&|_| f64::NAN, (30.0, f64::NAN), 100.0), None);
}

#[test]
fn the_feedforward_of_bad_inputs_is_nan_not_a_panic() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let mem = npm.init(40.0);
    let nan = f64::NAN;
    for (t, r, sp) in [
        (40.0, nan, &[0.02][..]),
        (40.0, 0.0, &[0.02][..]),
        (40.0, -2.0, &[0.02][..]),
        (40.0, f64::INFINITY, &[0.02][..]),
        (nan, 2.0, &[0.02][..]),
        (40.0, 2.0, &[nan][..]),
        (40.0, 2.0, &[][..]),
    ] {
        let x = MpcInput {
            t,
            memory: &mem,
            u_prev: 0.3,
            r,
            bias: 0.0,
            setpoints: sp,
            t_hold: f64::NAN,
        };
        let (t_star, u_ff) = mpc.feedforward(&npm, &th, &x);
        assert!(
            t_star.is_nan() && u_ff.is_nan(),
            "{t} {r} {sp:?}: {t_star} {u_ff}"
        );
    }
}

#[test]
fn the_feedforward_goes_the_way_the_wire_has_to() {
    // Hot on the major loop, then cooled into the dead band: asking for slightly less
    // strain must heat (the wire cannot lose strain by cooling), even where the model's
    // output one way or the other is flat.
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let mut mem = npm.init(31.0);
    npm.step(&mut mem, 75.0);
    let y_here = npm.step(&mut mem, 70.0);
    let (heat, _) = ff(&mpc, &npm, &th, &mem, 70.0, y_here - 1e-3);
    let (cool, _) = ff(&mpc, &npm, &th, &mem, 70.0, y_here + 1e-3);
    assert!(heat > 70.0 && cool < 70.0, "heat {heat} cool {cool}");
}

#[test]
fn a_target_within_the_hold_band_holds_the_present_temperature() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let mut mem = npm.init(31.0);
    let y = npm.step(&mut mem, 70.0);
    let band = MpcSettings {
        hold_band: 2e-4,
        ..MpcSettings::default()
    };
    let mpc_band = Mpc::new(band).unwrap();
    let (t, u) = ff(&mpc_band, &npm, &th, &mem, 70.0, y + 1e-4);
    assert_eq!(t, 70.0);
    assert_eq!(u, th.steady_current(70.0, 2.0).clamp(0.15, 0.5));
    let (t0, _) = ff(&mpc, &npm, &th, &mem, 70.0, y + 1e-4);
    assert!(t0 < 70.0, "{t0}");
}

#[test]
fn a_held_target_is_kept_while_the_model_meets_it_there() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mut mem = npm.init(31.0);
    let y = npm.step(&mut mem, 70.0);
    // The estimate has dithered 0.3 K up since the target 70 C was chosen.
    let y_here = npm.step(&mut mem, 70.3);
    let ff_hold = |band: f64, t_hold: f64, sp: f64| {
        let mpc = Mpc::new(MpcSettings {
            hold_band: band,
            ..MpcSettings::default()
        })
        .unwrap();
        let x = MpcInput {
            t: 70.3,
            memory: &mem,
            u_prev: 0.3,
            r: 2.0,
            bias: 0.0,
            setpoints: &[sp],
            t_hold,
        };
        mpc.feedforward(&npm, &th, &x).0
    };
    let sp = 0.5 * (y + y_here);
    assert!((y - sp).abs() < 2e-4 && (y_here - sp).abs() < 2e-4);
    // Kept: the last target still meets the setpoint, though the present temperature does.
    assert_eq!(ff_hold(2e-4, 70.0, sp), 70.0);
    // Without a last target, the present temperature (the band as before).
    assert_eq!(ff_hold(2e-4, f64::NAN, sp), 70.3);
    // A last target the model no longer meets is dropped.
    let off = sp + 3e-4;
    assert!((npm.step(&mut { mem }, 70.0) - off).abs() > 2e-4);
    assert_ne!(ff_hold(2e-4, 70.0, off), 70.0);
    // No band, no holding: the inverse.
    let t_inv = ff_hold(0.0, 70.0, sp);
    assert!(t_inv != 70.0 && t_inv != 70.3, "{t_inv}");
}

#[test]
fn the_hold_band_applies_to_a_held_setpoint_only() {
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let s = MpcSettings {
        hold_band: 2e-4,
        ..MpcSettings::default()
    };
    let mpc = Mpc::new(s).unwrap();
    let mut mem = npm.init(31.0);
    let y = npm.step(&mut mem, 70.0);
    let held = [y + 1e-4];
    let mut moving = [y + 1e-4; 8];
    moving[0] = y;
    for (sp, is_held) in [(&held[..], true), (&moving[..], false)] {
        let x = MpcInput {
            t: 70.0,
            memory: &mem,
            u_prev: 0.3,
            r: 2.0,
            bias: 0.0,
            setpoints: sp,
            t_hold: f64::NAN,
        };
        let sol = mpc.solve(&npm, &th, &x);
        assert_eq!(
            sol.t_target == 70.0,
            is_held,
            "{sp:?}: T* = {}",
            sol.t_target
        );
    }
}

fn settings_strategy() -> impl Strategy<Value = MpcSettings> {
    (
        (1usize..4, 0usize..20, 1usize..=NU_MAX, 1usize..6),
        (0.0f64..0.2, 1e-3f64..100.0, 2.0f64..20.0, 0usize..12),
        (0.0f64..0.3, 0.05f64..0.3, 0.01f64..0.1),
        (
            any::<bool>(),
            0usize..3,
            prop_oneof![Just(1.0), 1e-4f64..1e-2],
            0.0f64..1.0,
        ),
    )
        .prop_map(
            |(
                (n1, extra, nu, block),
                (lambda, mu0, mu_factor, q),
                (u_min, span, ts),
                (marq, init, ys, tw),
            )| {
                MpcSettings {
                    n1,
                    n2: n1 + extra,
                    nu,
                    lambda,
                    mu0,
                    mu_factor,
                    max_iter: q,
                    tol: 0.0,
                    tol_step: 0.0,
                    u_min,
                    u_max: u_min + span,
                    ts,
                    damping: if marq {
                        Damping::Marquardt
                    } else {
                        Damping::Plain
                    },
                    y_scale: ys,
                    u_scale: if ys == 1.0 { 1.0 } else { span },
                    block,
                    init: [
                        InitialGuess::Hold,
                        InitialGuess::Feedforward,
                        InitialGuess::Best,
                    ][init],
                    terminal_weight: tw,
                    // Both ways, without another strategy in the tuple.
                    monotone: tw > 0.5,
                    hold_band: if tw > 0.5 { 1e-4 } else { 0.0 },
                }
            },
        )
}

fn weird() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -50.0f64..250.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
    ]
}

fn memory_for(npm: &Npm, hist: &[f64]) -> Memory {
    let mut m = npm.init(hist[0]);
    for t in hist {
        npm.step(&mut m, *t);
    }
    m
}

/// The memory's (branch, depth) after each predicted sample for control vector `u`.
fn signature(
    mpc: &Mpc,
    npm: &Npm,
    th: &ThermalParams,
    x: &MpcInput<'_>,
    u: &UVec,
) -> Vec<(Branch, usize)> {
    let s = mpc.settings();
    let mut m = *x.memory;
    let mut t = x.t;
    (1..=s.n2)
        .map(|j| {
            t = th.step(t, u[mpc.move_index(j - 1)], x.r, s.ts);
            npm.step(&mut m, t);
            (m.branch(), m.extrema().len())
        })
        .collect()
}

use crate::preisach::Branch;

/// Residuals and Jacobian rows at `u` (terminal target 70 C).
fn rows(
    mpc: &Mpc,
    npm: &Npm,
    th: &ThermalParams,
    x: &MpcInput<'_>,
    u: &UVec,
    n: usize,
) -> (Vec<f64>, Vec<UVec>) {
    let mut out = vec![(0.0, UVec::zeros()); n];
    assert_eq!(mpc.residuals(npm, th, x, u, 70.0, &mut out), n);
    out.into_iter().unzip()
}

#[test]
fn jacobian_carries_a_reversal_inside_the_prediction() {
    // Heat for one block, cool for the next: the wire reverses at a temperature that
    // depends on U[0], and the cooling branch's anchor moves with it.
    let npm = synthetic();
    let th = ThermalParams::thesis();
    let mut mem = npm.init(31.0);
    npm.step(&mut mem, 84.0);
    let s = MpcSettings {
        n2: 12,
        nu: 2,
        block: 5,
        ..MpcSettings::default()
    };
    let mpc = Mpc::new(s).unwrap();
    let x = MpcInput {
        t: 84.0,
        memory: &mem,
        u_prev: 0.4,
        r: 2.0,
        bias: 0.0,
        setpoints: &[0.02],
        t_hold: f64::NAN,
    };
    let u = UVec::from([0.5, 0.15, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let sig = signature(&mpc, &npm, &th, &x, &u);
    assert_eq!(sig[0], (Branch::Heating, 0));
    assert_eq!(sig[11], (Branch::Cooling, 1), "{sig:?}");
    let n = mpc.n_residuals();
    let (_, jac) = rows(&mpc, &npm, &th, &x, &u, n);
    let h = 1e-7;
    let (mut up, mut um) = (u, u);
    up[0] += h;
    um[0] -= h;
    let (rp, _) = rows(&mpc, &npm, &th, &x, &up, n);
    let (rm, _) = rows(&mpc, &npm, &th, &x, &um, n);
    // Sample 12 (residual 10) is 6 samples after the reversal.
    let fd = (rp[10] - rm[10]) / (2.0 * h);
    assert!(
        (fd - jac[10][0]).abs() < 1e-5 * (1.0 + fd.abs()),
        "fd {fd} analytic {}",
        jac[10][0]
    );
    // Without the anchor's dependence the derivative would be far off.
    let slope_only = {
        let mut m = mem;
        let mut t = 84.0;
        let mut dt = 0.0;
        let mut d = 0.0;
        for j in 0..12 {
            let (nt, a, b) = th.step_partials(t, u[mpc.move_index(j)], 2.0, s.ts);
            dt = a * dt + if j < 5 { b } else { 0.0 };
            t = nt;
            d = -npm.step_slope(&mut m, t).1 * dt / s.y_scale;
        }
        d
    };
    assert!(
        (slope_only - fd).abs() > 0.1 * fd.abs(),
        "slope-only {slope_only} fd {fd}"
    );
}

proptest! {
    #![proptest_config(crate::proptest_cases(256))]

    #[test]
    fn u_stays_within_bounds_and_solves_are_deterministic(
        s in settings_strategy(),
        hist in proptest::collection::vec(20.0f64..140.0, 1..20),
        t in weird(),
        u_prev in prop_oneof![-1.0f64..2.0, Just(f64::NAN)],
        r in prop_oneof![0.5f64..5.0, Just(0.0), Just(f64::NAN)],
        sp in proptest::collection::vec(prop_oneof![20 => -0.01f64..0.05, 1 => Just(f64::NAN)], 0..30),
        bias in -0.01f64..0.01,
    ) {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mem = memory_for(&npm, &hist);
        let mpc = Mpc::new(s).unwrap();
        let x = MpcInput { t, memory: &mem, u_prev, r, bias, setpoints: &sp, t_hold: f64::NAN };
        let a = mpc.solve(&npm, &th, &x);
        let b = mpc.solve(&npm, &th, &x);
        prop_assert!(a.u >= s.u_min && a.u <= s.u_max, "{:?}", a);
        prop_assert!(a.u_vec.iter().all(|v| *v >= s.u_min && *v <= s.u_max));
        prop_assert!(a.iterations <= s.max_iter);
        prop_assert_eq!(a.u.to_bits(), b.u.to_bits());
        prop_assert_eq!(a.cost.to_bits(), b.cost.to_bits());
        prop_assert_eq!(a.u_vec.map(f64::to_bits), b.u_vec.map(f64::to_bits));
        prop_assert_eq!(a.status, b.status);
        if a.status.is_fault() {
            prop_assert_eq!(a.u, s.u_min);
        } else {
            prop_assert!(a.cost.is_finite() && a.cost >= 0.0);
        }
    }

    #[test]
    fn the_feedforward_goes_the_wires_way_or_holds_in_the_band(
        hist in proptest::collection::vec(20.0f64..140.0, 1..20),
        t in 20.0f64..140.0,
        y in -0.01f64..0.05,
        band in prop_oneof![Just(0.0), 1e-5f64..3e-3],
    ) {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mem = memory_for(&npm, &hist);
        let mpc = Mpc::new(MpcSettings { hold_band: band, ..MpcSettings::default() }).unwrap();
        let x = MpcInput { t, memory: &mem, u_prev: 0.3, r: 2.0, bias: 0.0, setpoints: &[y], t_hold: f64::NAN };
        let (t_star, u_ff) = mpc.feedforward(&npm, &th, &x);
        let mut m = mem;
        let miss = npm.step(&mut m, t) - y;
        let (cold, hot) = (th.steady_state(0.15, 2.0), th.steady_state(0.5, 2.0));
        let here = t.clamp(cold, hot);
        prop_assert!((0.15..=0.5).contains(&u_ff), "u_ff {}", u_ff);
        if miss.abs() <= band {
            prop_assert_eq!(t_star, t);
        } else if miss > 0.0 {
            // Too much strain: this wire loses it by heating, never by cooling.
            prop_assert!(here <= t_star && t_star <= hot, "{} {} {}", t, t_star, miss);
        } else {
            prop_assert!(cold <= t_star && t_star <= here, "{} {} {}", t, t_star, miss);
        }
        // Stopped inside the range: the output crosses the target there (a root, or a
        // wipe-out jump across it, where the search ends within its 1e-4 C bracket).
        let f = |temp: f64| {
            let mut m = mem;
            npm.step(&mut m, temp) - y
        };
        if miss.abs() > band && t_star != here && t_star != hot && t_star != cold {
            let crosses = (f(t_star - 2e-4) > 0.0) != (f(t_star + 2e-4) > 0.0);
            prop_assert!(f(t_star).abs() < 1e-6 || crosses, "{} at {}", f(t_star), t_star);
        }
    }

    #[test]
    fn lm_never_accepts_a_worse_cost_and_ends_no_worse_than_it_started(
        s in settings_strategy(),
        hist in proptest::collection::vec(20.0f64..140.0, 1..20),
        t in 20.0f64..140.0,
        u_prev in 0.0f64..0.6,
        sp in -0.005f64..0.045,
        bias in -0.005f64..0.005,
    ) {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mem = memory_for(&npm, &hist);
        let mpc = Mpc::new(s).unwrap();
        let sps = [sp];
        let x = MpcInput { t, memory: &mem, u_prev, r: 2.0, bias, setpoints: &sps, t_hold: f64::NAN };
        let mut costs = Vec::new();
        let sol = mpc.solve_observed(&npm, &th, &x, |it| costs.push(*it));
        let mut current = f64::INFINITY;
        for it in &costs {
            prop_assert!(it.cost <= current, "cost rose: {:?}", costs);
            if it.accepted {
                prop_assert!(it.trial_cost < it.cost);
            }
            current = it.cost;
        }
        if let (Some(first), false) = (costs.first(), sol.status.is_fault()) {
            prop_assert!(sol.cost <= first.cost);
        }
        // The reported cost is the cost of the reported vector.
        let t_term = if sol.t_target.is_finite() { sol.t_target } else { t };
        prop_assert_eq!(mpc.cost(&npm, &th, &x, &sol.u_vec, t_term).to_bits(), sol.cost.to_bits());
    }

    #[test]
    fn jacobian_matches_finite_differences_away_from_reversals(
        s in settings_strategy(),
        hist in proptest::collection::vec(20.0f64..140.0, 1..20),
        t in 25.0f64..135.0,
        u in proptest::array::uniform8(0.05f64..0.6),
        sp in proptest::collection::vec(-0.005f64..0.045, 1..10),
    ) {
        let npm = synthetic();
        let th = ThermalParams::thesis();
        let mem = memory_for(&npm, &hist);
        let mpc = Mpc::new(s).unwrap();
        let x = MpcInput { t, memory: &mem, u_prev: 0.3, r: 2.0, bias: 0.001, setpoints: &sp, t_hold: f64::NAN };
        let u = UVec::from(u);
        let n = mpc.n_residuals();
        let (r0, jac) = rows(&mpc, &npm, &th, &x, &u, n);
        let sig = signature(&mpc, &npm, &th, &x, &u);
        let h = 1e-7;
        for i in 0..s.nu {
            let (mut up, mut um) = (u, u);
            up[i] += h;
            um[i] -= h;
            // A reversal or wipe-out moving between the perturbed runs is a kink: skip.
            if signature(&mpc, &npm, &th, &x, &up) != sig || signature(&mpc, &npm, &th, &x, &um) != sig {
                continue;
            }
            let (rp, _) = rows(&mpc, &npm, &th, &x, &up, n);
            let (rm, _) = rows(&mpc, &npm, &th, &x, &um, n);
            for k in 0..n {
                let fd = (rp[k] - rm[k]) / (2.0 * h);
                let an = jac[k][i];
                prop_assert!(
                    (fd - an).abs() <= 1e-5 * (1.0 + an.abs()) + 1e-7 * r0[k].abs(),
                    "residual {} column {}: fd {} analytic {}", k, i, fd, an
                );
            }
        }
        // Columns beyond nu are zero.
        for row in &jac {
            for i in s.nu..NU_MAX {
                prop_assert_eq!(row[i], 0.0);
            }
        }
    }
}

/// `predict_outputs` is the solver's own prediction: on random currents (one per sample),
/// histories and both envelope settings, with latent heat, it equals the strains the residuals
/// imply (`y = yd - r y_scale - bias`) to rounding.
#[test]
fn predict_outputs_is_the_solvers_prediction() {
    let mut rng = crate::rng::Rng::new(11);
    let mut th = ThermalParams::thesis();
    th.latent_heat_j_per_g = 20.0;
    for case in 0..200 {
        let s = MpcSettings {
            n1: 1,
            n2: 8,
            nu: 8,
            block: 1,
            u_min: 0.0,
            terminal_weight: 0.0,
            monotone: case % 2 == 0,
            ..MpcSettings::default()
        };
        let mpc = Mpc::new(s).unwrap();
        let npm = crate::preisach::tests::synthetic();
        let mut mem = npm.init(30.0);
        let t = 40.0 + 80.0 * rng.uniform();
        npm.step(&mut mem, 40.0 + 90.0 * rng.uniform());
        npm.step(&mut mem, t);
        let mut u = UVec::zeros();
        for i in 0..8 {
            u[i] = 0.5 * rng.uniform();
        }
        let sp = [0.02];
        let x = MpcInput {
            t,
            memory: &mem,
            u_prev: 0.2,
            r: 2.0,
            bias: 1e-3,
            setpoints: &sp,
            t_hold: f64::NAN,
        };
        let mut rows = vec![(0.0, UVec::zeros()); mpc.n_residuals()];
        mpc.residuals(&npm, &th, &x, &u, f64::NAN, &mut rows);
        let mut out = [0.0; 8];
        mpc.predict_outputs(&npm, &th, &x, u.as_slice(), &mut out);
        for j in 0..8 {
            let y = 0.02 - rows[j].0 * s.y_scale;
            assert!(
                (out[j] - y).abs() < 1e-12,
                "case {case} j {j}: {} vs {y}",
                out[j]
            );
        }
    }
    // No currents: NaN, no panic.
    let mpc = Mpc::new(MpcSettings::default()).unwrap();
    let npm = crate::preisach::tests::synthetic();
    let mem = npm.init(30.0);
    let x = MpcInput {
        t: 30.0,
        memory: &mem,
        u_prev: 0.2,
        r: 2.0,
        bias: 0.0,
        setpoints: &[],
        t_hold: f64::NAN,
    };
    let mut out = [0.0; 3];
    mpc.predict_outputs(&npm, &th, &x, &[], &mut out);
    assert!(out.iter().all(|v| v.is_nan()));
}
