use super::model::*;
use super::*;
use crate::example::adaptation::{experiment, open_loop, perturbed, trajectory};
use crate::mlp;
use crate::preisach::tests::synthetic;
use crate::preisach::{Active, Branch, Memory};
use proptest::prelude::*;

/// The state a rejected update must not touch: everything but the health counters.
fn filter_state(a: &Anpm) -> String {
    let mut c = a.clone();
    c.health = EkfHealth::default();
    serde_json::to_string(&c).unwrap()
}

fn all_finite(a: &Anpm) -> bool {
    let tables = [Branch::Heating, Branch::Cooling].iter().all(|b| {
        a.npm()
            .table(*b)
            .weights
            .iter()
            .all(|w| w.iter().all(|v| v.is_finite()))
    });
    tables
        && a.p().iter().all(|v| v.is_finite())
        && a.foa_cov
            .iter()
            .chain(a.fod_cov.iter())
            .all(|c| c.iter().all(|v| v.is_finite()))
}

fn min_eigenvalue(p: &PairCov) -> f64 {
    p.symmetric_eigen().eigenvalues.min()
}

/// One-step-ahead errors of the ANPM and of the offline NPM on the static-truth experiment.
#[test]
fn adapted_one_step_error_is_far_below_offline() {
    for (settings, factor) in [(EkfSettings::default(), 0.1), (EkfSettings::thesis(), 0.2)] {
        let o = experiment(settings, 3000, 5, false);
        println!(
            "{:?}: one step {:.2e} (offline {:.2e}), 3 ahead {:.2e}, rejected {}",
            settings.scaling, o.one_step, o.one_step_offline, o.ahead[0], o.rejected
        );
        assert!(o.one_step_offline > 3e-3, "the truth differs: {o:?}");
        assert!(o.one_step < factor * o.one_step_offline, "{o:?}");
        assert!(o.ahead[0] < factor * o.one_step_offline, "{o:?}");
        assert!(!o.diverged, "{o:?}");
    }
}

/// The default keeps the model good a few seconds ahead where the thesis preset does not.
#[test]
fn default_predicts_further_ahead_than_thesis() {
    let d = experiment(EkfSettings::default(), 4000, 6, false);
    let t = experiment(EkfSettings::thesis(), 4000, 6, false);
    println!(
        "100 ahead: default {:.2e}, thesis {:.2e}; bend {:.3} vs {:.3}",
        d.ahead[2], t.ahead[2], d.bend, t.bend
    );
    assert!(d.ahead[2] < 0.5 * t.ahead[2], "{d:?} {t:?}");
    assert!(d.bend < t.bend, "{d:?} {t:?}");
}

#[test]
fn nonfinite_and_absurd_inputs_never_reach_the_state() {
    let npm = synthetic();
    for settings in [EkfSettings::default(), EkfSettings::thesis()] {
        let mut a = Anpm::new(npm.clone(), settings).unwrap();
        let mut m = npm.init(40.0);
        let bad = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e300,
            -1e300,
            1e10,
        ];
        for k in 0..300 {
            let t = 40.0 + 50.0 * (k as f64 * 0.05).sin();
            let y = a.predict(&m, t) + 1e-3;
            let before = filter_state(&a);
            let (_, r) = a.step(&mut m, t, bad[k % bad.len()]);
            match bad[k % bad.len()] {
                v if !v.is_finite() => {
                    assert_eq!(
                        r.status,
                        EkfStatus::Skipped(SkipReason::NonFiniteMeasurement)
                    )
                }
                _ => assert_eq!(
                    r.status,
                    EkfStatus::Rejected(RejectReason::InnovationTooLarge)
                ),
            }
            assert_eq!(before, filter_state(&a));
            for t_bad in [f64::NAN, f64::INFINITY] {
                let (yp, r) = a.step(&mut m, t_bad, y);
                assert!(yp.is_nan());
                assert_eq!(
                    r.status,
                    EkfStatus::Skipped(SkipReason::NonFiniteTemperature)
                );
            }
            assert_eq!(before, filter_state(&a));
            a.step(&mut m, t, y);
            assert!(all_finite(&a));
        }
        assert!(a.health().updated > 0 && a.health().rejected > 0 && a.health().skipped > 0);
    }
}

#[test]
fn rejections_of_every_kind_leave_the_state_bit_identical() {
    let npm = synthetic();
    let tight = [
        (
            EkfSettings {
                max_weight_step: 1e-9,
                ..EkfSettings::default()
            },
            RejectReason::WeightStep,
        ),
        (
            EkfSettings {
                max_curve_dev: Some(1e-9),
                ..EkfSettings::default()
            },
            RejectReason::CurveDeviation,
        ),
        (
            EkfSettings {
                max_weight_abs: 1.0,
                ..EkfSettings::thesis()
            },
            RejectReason::WeightBound,
        ),
        (
            EkfSettings {
                max_innovation: 1e-6,
                ..EkfSettings::default()
            },
            RejectReason::InnovationTooLarge,
        ),
    ];
    for (settings, reason) in tight {
        let mut a = Anpm::new(npm.clone(), settings).unwrap();
        let mut m = npm.init(30.0);
        for k in 0..40 {
            let t = 30.0 + 2.0 * k as f64;
            let y = a.predict(&m, t) + 2e-3;
            let before = filter_state(&a);
            let (_, r) = a.step(&mut m, t, y);
            assert_eq!(r.status, EkfStatus::Rejected(reason), "{settings:?}");
            assert_eq!(before, filter_state(&a));
            assert!(r.innovation.is_finite());
        }
        assert_eq!(a.health().rejected, 40);
        assert!(a.diverged() == (40 >= settings.max_consecutive_rejections));
    }
}

/// Deviation of the active pair's adapted curves from the offline ones at `temp`.
fn pair_dev(a: &Anpm, active: &Active, temp: f64) -> f64 {
    let (tab, off) = (
        a.npm().table(active.branch),
        a.offline().table(active.branch),
    );
    [active.pair.i1, active.pair.i2]
        .iter()
        .map(|&i| (mlp::value(&tab.weights[i], temp) - mlp::value(&off.weights[i], temp)).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_band_holds_where_the_update_fits_not_only_on_the_grid() {
    // A grid of two points (the table's ends) says nothing about the middle: the band
    // must still hold at the sample and at the branch's anchor, where the update bends
    // the curves (a bump at T_mem shifts every later prediction of the branch).
    let npm = synthetic();
    let band = 1e-3;
    let s = EkfSettings {
        max_curve_dev: Some(band),
        curve_dev_points: 2,
        ..EkfSettings::default()
    };
    let mut a = Anpm::new(npm.clone(), s).unwrap();
    let mut m = npm.init(30.0);
    let (mut updated, mut kept_in_band) = (0, 0);
    for k in 0..4000 {
        // Minor loops through the transformation, the wire 4e-3 longer than the model.
        let t = 60.0 + 25.0 * (k as f64 * 0.013).sin() + 8.0 * (k as f64 * 0.071).sin();
        let y = a.offline().output(&a.offline().active(&m), t) + 4e-3;
        let (_, r) = a.step(&mut m, t, y);
        let active = a.npm().active(&m);
        match r.status {
            EkfStatus::Updated => {
                updated += 1;
                let anchor = active.anchor.map_or(t, |e| e.t);
                for temp in [t, anchor] {
                    assert!(pair_dev(&a, &active, temp) <= band, "k {k} at {temp}");
                }
            }
            EkfStatus::Rejected(RejectReason::CurveDeviation) => kept_in_band += 1,
            _ => {}
        }
    }
    assert!(
        updated > 100 && kept_in_band > 0,
        "{updated} {kept_in_band}"
    );
}

/// Updates and wrong-way rejections on cooling branches whose adapted curves run the
/// wrong way (the FOD outputs mirrored: the wire shortens as it cools), the measurements
/// `offset` from the prior: below it (< 0) asks for more of the wrong way, above for less.
fn mirrored_run(guard: Option<f64>, offset: f64) -> (u64, u64, bool) {
    let npm = synthetic();
    let s = EkfSettings {
        max_wrong_way: guard,
        max_curve_dev: None,
        ..EkfSettings::default()
    };
    let mut a = Anpm::new(npm.clone(), s).unwrap();
    for w in a.npm.fod.weights.iter_mut() {
        for i in 4..7 {
            w[i] = -w[i];
        }
    }
    let mut m = npm.init(30.0);
    let (mut updated, mut wrong_way) = (0, 0);
    for cycle in 0..5 {
        for k in 0..=70 {
            a.npm().step(&mut m, 30.0 + k as f64);
        }
        for k in 1..=100 {
            let t = 100.0 - 0.4 * k as f64 - cycle as f64;
            let y = a.predict(&m, t) + offset;
            let (_, r) = a.step(&mut m, t, y);
            match r.status {
                EkfStatus::Updated => updated += 1,
                EkfStatus::Rejected(RejectReason::WrongWay) => wrong_way += 1,
                _ => {}
            }
        }
    }
    (updated, wrong_way, a.diverged())
}

#[test]
fn no_update_turns_a_branch_further_against_the_wire() {
    // More of the wrong way: rejected with the guard (a designed limit: hundreds of
    // rejections in a row do not count as divergence); accepted without.
    let (updated, wrong, diverged) = mirrored_run(Some(0.0), -1e-3);
    assert!(
        wrong > 100 && updated < wrong / 10 && !diverged,
        "{updated} {wrong}"
    );
    let (updated, wrong, _) = mirrored_run(None, -1e-3);
    assert!(updated > 100 && wrong == 0, "{updated} {wrong}");
    // Back toward the wire's direction: accepted.
    let (updated, wrong, _) = mirrored_run(Some(0.0), 1e-3);
    assert!(updated > 100 && wrong < updated / 10, "{updated} {wrong}");
}

#[test]
fn post_fit_worse_is_rejected() {
    // A prior covariance far too large on the input weights (output-scaled, 0.01 strain^2
    // each): one linearised step overshoots the sigmoids.
    let npm = synthetic();
    let s = EkfSettings {
        p0: 1e-2,
        p_max: 1e-2,
        iterations: 1,
        max_post_ratio: 1.0,
        post_slack: 0.0,
        max_curve_dev: None,
        max_weight_step: 1e6,
        max_weight_abs: 1e9,
        ..EkfSettings::default()
    };
    let mut a = Anpm::new(npm.clone(), s).unwrap();
    let mut m = npm.init(30.0);
    let mut seen = false;
    for k in 0..200 {
        let t = 30.0 + 0.5 * k as f64;
        let y = a.predict(&m, t) + 5e-3;
        let before = filter_state(&a);
        let (_, r) = a.step(&mut m, t, y);
        if r.status == EkfStatus::Rejected(RejectReason::PostFitWorse) {
            seen = true;
            assert!(r.innovation_post.abs() > r.innovation.abs());
            assert_eq!(before, filter_state(&a));
        }
        assert!(all_finite(&a));
    }
    assert!(seen);
}

#[test]
fn joseph_form_equals_the_thesis_form() {
    let npm = synthetic();
    let mut a = Anpm::new(
        npm.clone(),
        EkfSettings {
            iterations: 1,
            ..EkfSettings::default()
        },
    )
    .unwrap();
    let mut m = npm.init(30.0);
    for t in [40.0, 60.0, 80.0, 70.0, 75.0] {
        let y = a.predict(&m, t) + 1e-3;
        a.step(&mut m, t, y);
    }
    let t = 74.0;
    npm.step(&mut m, t);
    let active = a.npm.active(&m);
    let key = PairKey {
        branch: active.branch,
        i1: active.pair.i1,
        i2: active.pair.i2,
    };
    let metric = a.pair_scale(key);
    let mut p = a.pair_cov(key);
    for i in 0..N_PAIR {
        p[(i, i)] += a.settings.q * metric[i];
    }
    let w = a.npm.pair_weights(&active);
    let (_, h) = a.npm.output_grad(&active, &w, t);
    let k = p * h / (h.dot(&(p * h)) + a.settings.r);
    let thesis = (PairCov::identity() - k * h.transpose()) * p;
    let (ok, _, _, _) = match a.compute(&active, &w, t, a.npm.output(&active, t) + 1e-3, 1e-3) {
        Ok((w, p, post, n)) => ((w, p), post, n, ()),
        Err(_) => panic!("rejected"),
    };
    let rel = (ok.1 - thesis).abs().max() / thesis.abs().max();
    assert!(rel < 1e-9, "{rel}");
}

#[test]
fn a_curve_with_zero_weight_never_moves() {
    let npm = synthetic();
    let mut a = Anpm::new(npm.clone(), EkfSettings::thesis()).unwrap();
    let mut m = npm.init(30.0);
    // Heating on the major curve: FOA[0] with weight 1, FOA[1] with weight 0.
    let foa1 = a.npm().foa.weights[1];
    for k in 0..50 {
        let t = 30.0 + k as f64;
        let (_, r) = a.step(&mut m, t, npm.step(&mut npm.init(30.0), t) + 2e-3);
        assert_eq!(r.status, EkfStatus::Updated);
    }
    assert_ne!(a.npm().foa.weights[0], npm.foa.weights[0]);
    assert_eq!(a.npm().foa.weights[1], foa1);
    // The cross-covariance built on an anchored (0, 1) pair cannot move it later either.
    let mut a = Anpm::new(npm.clone(), EkfSettings::thesis()).unwrap();
    let mut m = npm.init(20.0);
    for t in [80.0, 34.0, 60.0] {
        for _ in 0..5 {
            let y = a.predict(&m, t) + 1e-3;
            a.step(&mut m, t, y);
        }
    }
    assert_eq!(a.key().map(|k| (k.i1, k.i2)), Some((0, 1)));
    let foa1 = a.npm().foa.weights[1];
    for t in [130.0, 131.0] {
        let y = a.predict(&m, t) + 1e-3;
        a.step(&mut m, t, y);
    }
    assert!(m.extrema().is_empty());
    assert_eq!(a.npm().foa.weights[1], foa1);
}

#[test]
fn each_curve_keeps_its_covariance_across_pair_changes() {
    let npm = synthetic();
    let mut a = Anpm::new(npm.clone(), EkfSettings::default()).unwrap();
    let mut m = npm.init(30.0);
    for k in 0..30 {
        let t = 30.0 + 0.5 * k as f64;
        let y = a.predict(&m, t) + 1e-3;
        a.step(&mut m, t, y);
    }
    let key = a.key().unwrap();
    let block = a.curve_cov(key.branch, key.i1).unwrap();
    let initial = CurveCov::from_diagonal(&(a.foa_scale[key.i1] * a.settings.p0));
    assert_ne!(block, initial);
    // Cool from the 44.5 C peak: an FOD pair takes over.
    for k in 0..20 {
        let t = 44.0 - 0.5 * k as f64;
        let y = a.predict(&m, t) - 1e-3;
        a.step(&mut m, t, y);
    }
    assert_eq!(a.key().unwrap().branch, Branch::Cooling);
    assert_eq!(a.curve_cov(key.branch, key.i1).unwrap(), block);
    assert_eq!(a.foa_cov[key.i1], block);
    // Heating past the peak wipes the loop out: back on the major curve, same block.
    let t = 50.0;
    a.npm().step(&mut m, t);
    assert_eq!(a.pair_cov(key).fixed_view::<7, 7>(0, 0).into_owned(), block);
}

#[test]
fn divergence_is_detected_and_reset_restores_the_offline_model() {
    let npm = synthetic();
    let s = EkfSettings {
        p0: 1e-14,
        p_max: 1e-14,
        q: 0.0,
        divergence_window: 50,
        ..EkfSettings::default()
    };
    let mut a = Anpm::new(npm.clone(), s).unwrap();
    // An adapted table gone wrong: every FOA curve shifted 10 C.
    for w in a.npm.foa.weights.iter_mut() {
        w[2] -= w[0] * 10.0;
        w[3] -= w[1] * 10.0;
    }
    let mut m = npm.init(30.0);
    let mut mo = npm.init(30.0);
    let mut when = None;
    for k in 0..400 {
        let t = 75.0 + 45.0 * (k as f64 * 0.02).sin();
        let (_, r) = a.step(&mut m, t, npm.step(&mut mo, t));
        if r.diverged && when.is_none() {
            when = Some(k);
        }
    }
    // Not before the window has filled (the 50th update is k = 49).
    assert!(when.is_some_and(|k| k >= 49), "{when:?} {:?}", a.stats());
    a.reset_to_offline();
    assert!(!a.diverged());
    assert_eq!(a.npm(), a.offline());
    assert_eq!(a.key(), None);
    assert_eq!(a.health().resets, 1);
    assert_eq!(
        a.foa_cov[3],
        CurveCov::from_diagonal(&(a.foa_scale[3] * 1e-14))
    );
    // And the healthy model does not trip it.
    let mut m = npm.init(30.0);
    let mut mo = npm.init(30.0);
    for k in 0..400 {
        let t = 75.0 + 45.0 * (k as f64 * 0.02).sin();
        let (_, r) = a.step(&mut m, t, npm.step(&mut mo, t));
        assert!(!r.diverged);
    }
}

#[test]
fn snapshot_mid_run_then_continue_is_bit_identical() {
    let offline = synthetic();
    let truth = perturbed(&offline, 9, 3.0, 0.05, 0.02);
    let temps = trajectory(9, 1200, 30.0, 126.0);
    let ys = open_loop(&truth, &temps);
    for settings in [EkfSettings::default(), EkfSettings::thesis()] {
        let mut a = Anpm::new(offline.clone(), settings).unwrap();
        let mut m = offline.init(temps[0]);
        let mut b = None;
        let mut out_a = Vec::new();
        let mut out_b = Vec::new();
        for (k, (t, y)) in temps.iter().zip(&ys).enumerate() {
            if k == 600 {
                let text = serde_json::to_string(&(&a, &m)).unwrap();
                b = Some(serde_json::from_str::<(Anpm, Memory)>(&text).unwrap());
            }
            let (ya, ra) = a.step(&mut m, *t, *y);
            out_a.push((ya.to_bits(), ra.innovation.to_bits(), ra.p_trace.to_bits()));
            if let Some((bb, mb)) = b.as_mut() {
                let (yb, rb) = bb.step(mb, *t, *y);
                out_b.push((yb.to_bits(), rb.innovation.to_bits(), rb.p_trace.to_bits()));
            }
        }
        assert_eq!(&out_a[600..], &out_b[..]);
        let (bb, _) = b.unwrap();
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&bb).unwrap()
        );
        assert!(a.health().updated > 1000);
    }
}

#[test]
fn settings_serde_and_validation() {
    let s: EkfSettings = serde_json::from_str(r#"{"q": 0.5, "iterations": 3}"#).unwrap();
    assert_eq!((s.q, s.iterations, s.r), (0.5, 3, EkfSettings::default().r));
    let e = serde_json::from_str::<EkfSettings>(r#"{"qq": 1}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    let text = serde_json::to_string(&EkfSettings::thesis()).unwrap();
    assert_eq!(
        serde_json::from_str::<EkfSettings>(&text).unwrap(),
        EkfSettings::thesis()
    );
    assert!(EkfSettings::default().validate().is_ok() && EkfSettings::thesis().validate().is_ok());
    let t = EkfSettings::thesis();
    assert_eq!(
        (t.q, t.r, t.iterations, t.scaling),
        (0.1, 0.05, 2, Scaling::Identity)
    );
    for (bad, name) in [
        (EkfSettings { r: 0.0, ..t }, "ekf.r"),
        (EkfSettings { q: f64::NAN, ..t }, "ekf.q"),
        (EkfSettings { iterations: 0, ..t }, "ekf.iterations"),
        (EkfSettings { pull: 1.0, ..t }, "ekf.pull"),
        (EkfSettings { p_max: 0.01, ..t }, "ekf.p_max"),
        (
            EkfSettings {
                max_curve_dev: Some(-1.0),
                ..t
            },
            "ekf.max_curve_dev",
        ),
        (
            EkfSettings {
                curve_dev_points: 1,
                ..t
            },
            "ekf.curve_dev_points",
        ),
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
        assert!(Anpm::new(synthetic(), bad).is_err());
    }
}

#[test]
fn construction_checks_a_hand_built_model() {
    let mut npm = synthetic();
    npm.fod.weights.pop();
    let e = Anpm::new(npm, EkfSettings::default()).unwrap_err();
    assert!(e.to_string().contains("npm.fod"), "{e}");
}

#[test]
fn deserialisation_validates_the_state() {
    let a = Anpm::new(synthetic(), EkfSettings::default()).unwrap();
    let v: serde_json::Value = serde_json::to_value(&a).unwrap();
    let back: Anpm = serde_json::from_value(v.clone()).unwrap();
    assert_eq!(back, a);
    let mut bad = v.clone();
    bad["foa_cov"].as_array_mut().unwrap().pop();
    assert!(serde_json::from_value::<Anpm>(bad).is_err());
    let mut bad = v.clone();
    bad["p"][1] = serde_json::json!(1.0);
    assert!(serde_json::from_value::<Anpm>(bad)
        .unwrap_err()
        .to_string()
        .contains("symmetric"));
    let mut bad = v.clone();
    bad["npm"]["foa"]["levels"][1] = serde_json::json!(0.0);
    assert!(serde_json::from_value::<Anpm>(bad).is_err());
    let mut bad = v.clone();
    bad["key"] = serde_json::json!({"branch": "heating", "i1": 0, "i2": 99});
    assert!(serde_json::from_value::<Anpm>(bad).is_err());
    let mut bad = v;
    bad["extra"] = serde_json::json!(1);
    assert!(serde_json::from_value::<Anpm>(bad).is_err());
}

fn inputs() -> impl Strategy<Value = Vec<(f64, f64)>> {
    let t = prop_oneof![
        8 => 20.0f64..140.0,
        1 => Just(f64::NAN),
        1 => proptest::num::f64::ANY,
    ];
    let dy = prop_oneof![
        8 => -5e-3f64..5e-3,
        1 => Just(f64::NAN),
        1 => proptest::num::f64::ANY,
    ];
    proptest::collection::vec((t, dy), 1..80)
}

proptest! {
    #![proptest_config(crate::proptest_cases(48))]

    /// Any input: no panic, nothing non-finite stored, P exactly symmetric and PSD, and a
    /// rejected update leaves the filter state bit-identical.
    #[test]
    fn any_input_keeps_the_state_sane(seq in inputs(), thesis in any::<bool>()) {
        let npm = synthetic();
        let s = if thesis { EkfSettings::thesis() } else { EkfSettings::default() };
        let mut a = Anpm::new(npm.clone(), s).unwrap();
        let mut m = npm.init(seq[0].0);
        for (t, dy) in seq {
            let y = a.predict(&m, t) + dy;
            let before = filter_state(&a);
            let (_, r) = a.step(&mut m, t, y);
            prop_assert!(all_finite(&a));
            let p = a.p();
            prop_assert!(p == &p.transpose());
            prop_assert!(min_eigenvalue(p) >= -1e-12 * p.trace().max(1e-300));
            match r.status {
                EkfStatus::Updated => {
                    prop_assert!(r.innovation.is_finite() && r.innovation_post.is_finite());
                    prop_assert_eq!(r.iterations, s.iterations);
                }
                _ => prop_assert_eq!(&before, &filter_state(&a)),
            }
        }
    }

    /// Determinism: the same inputs give the same bits.
    #[test]
    fn deterministic(seq in inputs()) {
        let npm = synthetic();
        let run = || {
            let mut a = Anpm::new(npm.clone(), EkfSettings::default()).unwrap();
            let mut m = npm.init(seq[0].0);
            for (t, dy) in &seq {
                let y = a.predict(&m, *t) + dy;
                a.step(&mut m, *t, y);
            }
            serde_json::to_string(&(a, m)).unwrap()
        };
        prop_assert_eq!(run(), run());
    }
}
