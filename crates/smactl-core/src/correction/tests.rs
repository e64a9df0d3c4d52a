use super::*;
use crate::rng::Rng;
use proptest::prelude::*;

#[test]
fn kalata_gains_span_persistence_to_none() {
    let (a, b) = kalata_gains(0.0);
    assert!(a.abs() < 1e-12 && b.abs() < 1e-12, "{a} {b}");
    let (a, b) = kalata_gains(1e6);
    assert!((a - 1.0).abs() < 1e-3 && (b - 2.0).abs() < 1e-2, "{a} {b}");
    // lambda 0.1: alpha 0.36, beta 0.08 (Kalata 1984, table values).
    let (a, b) = kalata_gains(0.1);
    assert!(
        (a - 0.36).abs() < 1e-12 && (b - 0.08).abs() < 1e-12,
        "{a} {b}"
    );
}

/// A smooth ramp-and-sine strain with white noise, the model a constant offset plus a
/// jump: the trend filter beats persistence, learns the noise and ignores the jump.
#[test]
fn the_trend_filter_beats_persistence_on_a_smooth_noisy_strain() {
    let s = CorrectionSettings::default();
    let mut rng = Rng::new(7);
    let sigma = 2e-5;
    let truth = |k: usize| 0.02 + 0.01 * (k as f64 * 0.003).sin();
    let mut f = Trend::new(&s);
    let (mut e_f, mut e_p, mut n) = (0.0, 0.0, 0);
    let mut y_last = f64::NAN;
    for k in 0..20_000 {
        let model = truth(k) + 1e-3 + if k > 10_000 { 3e-3 } else { 0.0 };
        let y = truth(k) + sigma * rng.normal();
        let pred = f.predict(&s, model);
        if k > 2000 {
            e_f += (pred - truth(k)).powi(2);
            e_p += (y_last - truth(k)).powi(2);
            n += 1;
        }
        f.update(&s, model, model, y);
        y_last = y;
    }
    let (rf, rp) = ((e_f / n as f64).sqrt(), (e_p / n as f64).sqrt());
    assert!(rf < 0.7 * rp, "trend {rf:.3e} persistence {rp:.3e}");
    let ratio = f.noise_var.sqrt() / sigma;
    assert!((ratio - 1.0).abs() < 0.2, "noise / truth {ratio:.3}");
}

#[test]
fn the_lost_test_fires_only_when_the_adapted_model_is_far_worse() {
    let base = CorrectionSettings::default();
    let s = CorrectionSettings {
        lost_window: 300,
        ..base
    };
    let mut t = LostTest::default();
    let fired = (0..1000).any(|_| t.add(&s, 2e-4, 1e-4, 1e-8));
    assert!(!fired, "a ratio of 4 in squares is not more than 4");
    let first = (0..1000).position(|_| t.add(&s, 3e-3, 1e-4, 1e-8));
    assert!(first.is_some_and(|k| k < 300), "{first:?}");
    assert_eq!(t, LostTest::default(), "restarts after firing");
    let mut off = LostTest::default();
    let s0 = CorrectionSettings {
        lost_window: 0,
        ..s
    };
    assert!(!(0..1000).any(|_| off.add(&s0, 1.0, 0.0, 0.0)));
}

#[test]
fn settings_name_a_bad_field() {
    let d = CorrectionSettings::default();
    let cases = [
        (CorrectionSettings { accel: -1.0, ..d }, "correction.accel"),
        (
            CorrectionSettings {
                lost_ratio: 1.0,
                ..d
            },
            "lost_ratio",
        ),
        (
            CorrectionSettings {
                increment_gain: 2.0,
                ..d
            },
            "increment_gain",
        ),
        (
            CorrectionSettings {
                adapt_rate: f64::NAN,
                ..d
            },
            "adapt_rate",
        ),
    ];
    for (bad, name) in cases {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
    }
    assert!(d.validate().is_ok());
}

proptest! {
    #![proptest_config(crate::proptest_cases(256))]
    /// Any inputs: no panic, a finite state stays finite or the input is ignored.
    #[test]
    fn any_input_keeps_the_state_finite(
        xs in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, prop_oneof![Just(f64::NAN), -1.0f64..1.0]), 1..200)
    ) {
        let s = CorrectionSettings::default();
        let mut f = Trend::new(&s);
        for (m, d, y) in xs {
            let _ = f.predict(&s, m);
            f.update(&s, m, m + d * 1e-3, y);
            if f.level.is_finite() {
                prop_assert!(f.rate.is_finite() && f.noise_var > 0.0 && f.base(&s).is_finite() && f.accel > 0.0);
            }
        }
    }
}

/// A state from outside with NaN or infinite fields: no panic (the clip does not use
/// `f64::clamp`), and `is_valid` refuses it.
#[test]
fn a_broken_state_neither_panics_nor_passes() {
    let s = CorrectionSettings::default();
    for (rate, var) in [
        (f64::NAN, 1e-8),
        (f64::INFINITY, 1e-8),
        (0.0, f64::NAN),
        (0.0, -1.0),
    ] {
        let f = Trend {
            level: 0.02,
            rate,
            noise_var: var,
            ..Trend::new(&s)
        };
        let _ = f.predict(&s, 0.03);
        assert!(!f.is_valid(), "{rate} {var}");
    }
    assert!(Trend::new(&s).is_valid());
}

#[test]
fn after_a_gap_the_filter_starts_again_from_the_next_measurement() {
    let s = CorrectionSettings::default();
    let mut f = Trend::new(&s);
    // The wire and its model rising 1e-4 per sample, then six samples without a measurement.
    for k in 0..50 {
        let y = 1e-4 * f64::from(k);
        f.update(&s, y, y, y);
    }
    for _ in 0..6 {
        f.update(&s, f64::NAN, f64::NAN, f64::NAN);
    }
    assert_eq!(f.missed, 6);
    // Across the gap the prediction moves as the model did (not the stale rate alone).
    let model = 1e-4 * 56.0;
    let p = f.predict(&s, model);
    assert!((p - model).abs() < 2e-5, "{p}");
    // The next measurement restarts the filter there, whatever the wire did meanwhile.
    let y = model + 2e-3;
    f.update(&s, model, model, y);
    assert_eq!((f.level, f.rate, f.missed), (y, 0.0, 0));
    assert!(f.is_valid());
}
