use super::model::*;
use super::resample::*;
use super::state::*;
use super::*;
use proptest::prelude::*;

/// A Preisach-consistent table from a uniform density: F(a, b) = c (a - b)^2 / 2 and
/// f(a, b) = y0 + F(a, L0) - F(a, b).
fn analytic(a: f64, b: f64, l0: f64) -> f64 {
    let c = -1e-5;
    let big_f = |x: f64, y: f64| 0.5 * c * (x - y) * (x - y);
    0.045 + big_f(a, l0) - big_f(a, b)
}

fn analytic_model(levels: &[f64]) -> ClassicalPreisach {
    let l0 = levels[0];
    let table = (0..levels.len())
        .map(|i| {
            (0..=i)
                .map(|j| analytic(levels[i], levels[j], l0))
                .collect()
        })
        .collect();
    ClassicalPreisach::new(levels.to_vec(), table).unwrap()
}

fn levels13() -> Vec<f64> {
    (0..13).map(|i| 30.0 + 7.5 * i as f64).collect()
}

#[test]
fn validation_names_index_and_value() {
    let e = ClassicalPreisach::new(vec![1.0], vec![vec![0.0]]).unwrap_err();
    assert!(e.to_string().contains("at least 2 levels"), "{e}");
    let e = ClassicalPreisach::new(vec![1.0, 3.0, 2.0], vec![]).unwrap_err();
    assert!(
        e.to_string().contains("levels[2] = 2 <= levels[1] = 3"),
        "{e}"
    );
    let e = ClassicalPreisach::new(vec![1.0, f64::NAN], vec![]).unwrap_err();
    assert!(e.to_string().contains("levels[1] = NaN"), "{e}");
    let e = ClassicalPreisach::new(vec![1.0, 2.0], vec![vec![0.0]]).unwrap_err();
    assert!(e.to_string().contains("table has 1 rows"), "{e}");
    let e = ClassicalPreisach::new(vec![1.0, 2.0], vec![vec![0.0], vec![0.0]]).unwrap_err();
    assert!(e.to_string().contains("table[1] has 1 samples"), "{e}");
    let e = ClassicalPreisach::new(vec![1.0, 2.0], vec![vec![0.0], vec![0.0, f64::INFINITY]])
        .unwrap_err();
    assert!(e.to_string().contains("table[1][1] = inf"), "{e}");
}

#[test]
fn lookup_returns_samples_and_is_continuous_across_the_diagonal_cells() {
    let m = analytic_model(&levels13());
    let l = m.levels().to_vec();
    for i in 0..l.len() {
        for j in 0..=i {
            assert_eq!(m.lookup(l[i], l[j]), m.sample(i, j));
        }
    }
    // Continuity at the edges between a diagonal triangle and its square neighbours.
    for i in 0..l.len() - 1 {
        let mid = 0.5 * (l[i] + l[i + 1]);
        for (a, b) in [(mid, l[i]), (l[i + 1], mid)] {
            let eps = 1e-9;
            let d = (m.lookup(a + eps, b) - m.lookup(a - eps, b)).abs()
                + (m.lookup(a, b + eps) - m.lookup(a, b - eps)).abs();
            assert!(d < 1e-10, "jump {d} at ({a}, {b})");
        }
    }
}

#[test]
fn follows_major_ascending_branch_and_fods_at_the_samples() {
    let m = analytic_model(&levels13());
    let l = m.levels().to_vec();
    let mut s = m.init_state(l[0]).unwrap();
    assert_eq!(m.output(&s), m.sample(0, 0));
    for i in 1..l.len() {
        // Up from all-down to alpha_i, then down along FOD i.
        let mut s2 = m.init_state(l[0]).unwrap();
        let y = m.step(&mut s2, l[i]);
        assert!((y - m.sample(i, i)).abs() < 1e-15);
        for j in (0..i).rev() {
            let y = m.step(&mut s2, l[j]);
            assert!((y - m.sample(i, j)).abs() < 1e-15, "i={i} j={j}");
        }
        assert!(s2.is_empty(), "reaching L0 wipes everything");
        let _ = m.step(&mut s, l[i]);
    }
    // Between samples the bilinear table approximates the smooth consistent model.
    let mut s = m.init_state(l[0]).unwrap();
    m.step(&mut s, 101.3);
    let y = m.step(&mut s, 57.1);
    assert!((y - analytic(101.3, 57.1, l[0])).abs() < 2e-4);
}

#[test]
fn nan_leaves_memory_unchanged_and_inf_clamps() {
    let m = analytic_model(&levels13());
    let mut s = m.init_state(50.0).unwrap();
    m.step(&mut s, 90.0);
    m.step(&mut s, 60.0);
    let before = s;
    assert!(m.step(&mut s, f64::NAN).is_nan());
    assert_eq!(s, before);
    let y_hi = m.step(&mut s, f64::INFINITY);
    assert_eq!(s.input(), m.high());
    assert!(s.is_empty());
    assert_eq!(y_hi, m.step(&mut s.clone(), m.high()));
    let y_lo = m.step(&mut s, f64::NEG_INFINITY);
    assert_eq!(s.input(), m.low());
    assert!(s.is_empty());
    assert!((y_lo - m.sample(0, 0)).abs() < 1e-15);
    assert!(m.init_state(f64::NAN).is_err());
}

#[test]
fn overflow_drops_the_innermost_loop_and_counts() {
    let m = analytic_model(&levels13());
    let mut s = m.init_state(m.low()).unwrap();
    // A decaying oscillation: every value after the first is a reversal that nests.
    let values: Vec<f64> = (0..200)
        .map(|k| {
            let amp = 44.0 * (1.0 - k as f64 / 201.0);
            if k % 2 == 0 {
                75.0 + amp
            } else {
                75.0 - amp
            }
        })
        .collect();
    for (k, &v) in values.iter().enumerate() {
        let y = m.step(&mut s, v);
        assert!(y.is_finite());
        assert!(s.len() <= CAPACITY);
        let pushes = k as u64; // every value after the first pushes one extremum
        let expected = if pushes >= CAPACITY as u64 {
            (pushes - (CAPACITY as u64 - 1)) / 2
        } else {
            0
        };
        assert_eq!(s.overflows(), expected, "after {} values", k + 1);
        m.check_state(&s).unwrap();
    }
}

#[test]
fn state_serde_roundtrip_and_rejections() {
    let m = analytic_model(&levels13());
    let mut s = m.init_state(40.0).unwrap();
    for v in [100.0, 45.0, 90.0, 60.0, 70.5] {
        m.step(&mut s, v);
    }
    let js = serde_json::to_string(&s).unwrap();
    let back: ClassicalState = serde_json::from_str(&js).unwrap();
    assert_eq!(back, s);
    m.check_state(&back).unwrap();
    let bad = r#"{"extrema": [100.0, 45.0, 110.0], "input": 50.0, "overflows": 0}"#;
    let st: ClassicalState = serde_json::from_str(bad).unwrap();
    let e = m.check_state(&st).unwrap_err();
    assert!(e.to_string().contains("extrema[2] = 110"), "{e}");
    assert!(serde_json::from_str::<ClassicalState>(
        r#"{"extrema": [], "input": 50.0, "overflows": 0, "x": 1}"#
    )
    .is_err());
    let mjs = serde_json::to_string(&m).unwrap();
    let m2: ClassicalPreisach = serde_json::from_str(&mjs).unwrap();
    assert_eq!(m2, m);
    assert!(serde_json::from_str::<ClassicalPreisach>(
        r#"{"levels": [1.0, 0.5], "table": [[0.0], [0.0, 0.0]]}"#
    )
    .is_err());
}

#[test]
fn fods_resample_to_the_grid() {
    let levels = levels13();
    let l0 = levels[0];
    let curves: Vec<Vec<(f64, f64)>> = levels
        .iter()
        .map(|&a| {
            // Dense descending sweep from a to l0, in measurement order (descending T);
            // curve 0 is 401 copies of one point (averaged).
            let n = 400;
            (0..=n)
                .map(|k| {
                    let t = a - (a - l0) * k as f64 / n as f64;
                    (t, analytic(a, t, l0))
                })
                .collect()
        })
        .collect();
    let m = ClassicalPreisach::from_fods(levels.clone(), &curves).unwrap();
    for i in 0..levels.len() {
        for j in 0..=i {
            let want = analytic(levels[i], levels[j], l0);
            assert!(
                (m.sample(i, j) - want).abs() < 1e-7,
                "i={i} j={j} {} {want}",
                m.sample(i, j)
            );
        }
    }
    let mut short = curves.clone();
    short[5].retain(|&(t, _)| t > 50.0);
    let e = resample_fods(&levels, &short).unwrap_err();
    assert!(e.to_string().contains("FOD curve 5 covers"), "{e}");
    let mut dup = curves;
    let (t10, y10) = dup[3][10];
    dup[3].push((t10, y10 + 2e-3));
    let r = resample_fods(&levels, &dup).unwrap();
    assert!(r[3].iter().all(|v| v.is_finite()));
}

fn arb_model() -> impl Strategy<Value = ClassicalPreisach> {
    (2usize..10).prop_flat_map(|n| {
        (
            proptest::collection::vec(0.5f64..10.0, n - 1),
            proptest::collection::vec(-1.0f64..1.0, n * (n + 1) / 2),
        )
            .prop_map(move |(gaps, flat)| {
                let mut levels = vec![20.0];
                for g in gaps {
                    levels.push(levels[levels.len() - 1] + g);
                }
                let table = (0..n)
                    .map(|i| flat[tri(i, 0)..=tri(i, i)].to_vec())
                    .collect();
                ClassicalPreisach::new(levels, table).unwrap()
            })
    })
}

/// Inputs as fractions of the range, mapped onto [L0 - 5, L_{N-1} + 5] (some clamp).
fn to_input(m: &ClassicalPreisach, f: f64) -> f64 {
    let (lo, hi) = (m.low() - 5.0, m.high() + 5.0);
    lo + f * (hi - lo)
}

proptest! {
    #![proptest_config(crate::proptest_cases(256))]

    #[test]
    fn wiping_out_restores_the_trajectory_exactly(
        m in arb_model(),
        prefix in proptest::collection::vec(0.0f64..1.0, 0..30),
        a in 0.05f64..0.95,
        excursion in proptest::collection::vec(0.01f64..0.99, 1..20),
        tail in proptest::collection::vec(0.0f64..1.0, 1..30),
    ) {
        let mut s = m.init_state(m.low()).unwrap();
        for &f in &prefix {
            m.step(&mut s, to_input(&m, f));
        }
        let a = m.low() + a * (m.high() - m.low());
        m.step(&mut s, a);
        // The interval the minor loop may visit without touching older memory.
        let e = s.extrema();
        let (lo, hi) = if s.is_decreasing() {
            (a, e[e.len() - 1])
        } else {
            (if e.is_empty() { m.low() } else { e[e.len() - 1] }, a)
        };
        prop_assume!(hi > lo);
        let mut with_loop = s;
        for &f in &excursion {
            m.step(&mut with_loop, lo + f * (hi - lo));
        }
        m.step(&mut with_loop, a);
        prop_assert_eq!(with_loop, s);
        for &f in &tail {
            let x = to_input(&m, f);
            prop_assert_eq!(m.step(&mut with_loop, x).to_bits(), m.step(&mut s, x).to_bits());
        }
    }

    #[test]
    fn congruent_minor_loops_whatever_the_history(
        m in arb_model(),
        h1 in proptest::collection::vec(0.0f64..1.0, 0..30),
        h2 in proptest::collection::vec(0.0f64..1.0, 0..30),
        u1 in 0.0f64..0.45,
        u2 in 0.55f64..1.0,
        sweep in proptest::collection::vec(0.0f64..1.0, 1..20),
    ) {
        let span = m.high() - m.low();
        let (u1, u2) = (m.low() + 0.01 * span + u1 * span, m.low() + u2 * span);
        let run = |h: &[f64]| {
            let mut s = m.init_state(m.low()).unwrap();
            for &f in h {
                m.step(&mut s, to_input(&m, f));
            }
            m.step(&mut s, u2);
            let y1 = m.step(&mut s, u1);
            let mut xs: Vec<f64> = sweep.iter().map(|f| u1 + f * (u2 - u1)).collect();
            xs.sort_by(f64::total_cmp);
            xs.push(u2);
            let mut d: Vec<f64> = xs.iter().map(|&x| m.step(&mut s, x) - y1).collect();
            let y2 = m.step(&mut s, u2);
            xs.reverse();
            xs.push(u1);
            d.extend(xs.iter().map(|&x| m.step(&mut s, x) - y2));
            d
        };
        let (d1, d2) = (run(&h1), run(&h2));
        for (k, (x, y)) in d1.iter().zip(&d2).enumerate() {
            prop_assert!((x - y).abs() < 1e-12, "k = {}: {} vs {}", k, x, y);
        }
    }

    #[test]
    fn output_is_continuous_in_the_input(
        m in arb_model(),
        xs in proptest::collection::vec(0.0f64..1.0, 1..60),
        up in proptest::bool::ANY,
    ) {
        // Reversals, wiping and the diagonal cells must not make the output jump: a step of
        // 1e-9 of the range moves it by at most (slope bound) x (step).
        let mut s = m.init_state(m.low()).unwrap();
        for &f in &xs {
            m.step(&mut s, to_input(&m, f));
        }
        let y0 = m.output(&s);
        let d = 1e-9 * (m.high() - m.low()) * if up { 1.0 } else { -1.0 };
        let x1 = s.input() + d;
        let y1 = m.step(&mut s, x1);
        prop_assert!((y1 - y0).abs() < 2e-6, "jump {} for a step of {}", y1 - y0, d);
    }

    #[test]
    fn memory_is_bounded_valid_and_deterministic(
        m in arb_model(),
        xs in proptest::collection::vec(-0.2f64..1.2, 1..400),
    ) {
        let mut s = m.init_state(m.low()).unwrap();
        let mut s2 = s;
        for (k, &f) in xs.iter().enumerate() {
            let x = to_input(&m, f);
            let y = m.step(&mut s, x);
            prop_assert!(y.is_finite());
            prop_assert!(s.len() <= CAPACITY);
            prop_assert!(m.check_state(&s).is_ok(), "{:?}", m.check_state(&s));
            prop_assert_eq!(y.to_bits(), m.step(&mut s2, x).to_bits());
            if k == xs.len() / 2 {
                // A snapshot restored mid-run continues bit for bit.
                s2 = serde_json::from_str(&serde_json::to_string(&s2).unwrap()).unwrap();
            }
        }
        prop_assert_eq!(s, s2);
    }
}

/// Found by fuzzing (tests/fuzz_props.rs): levels and samples at the edge of f64 gave an
/// infinite output for finite inputs; they are refused now, and the largest allowed still gives
/// a finite output.
#[test]
fn a_table_at_the_edge_of_f64_is_refused() {
    let edge = vec![vec![f64::MAX], vec![f64::MAX, -f64::MAX]];
    assert!(ClassicalPreisach::new(vec![2.2250738585072014e-308, f64::MAX], edge).is_err());
    assert!(ClassicalPreisach::new(vec![-f64::MAX, 0.0], vec![vec![0.0], vec![0.0, 0.0]]).is_err());
    let m = MAX_MAGNITUDE;
    let model = ClassicalPreisach::new(vec![-m, m], vec![vec![m], vec![-m, m]]).unwrap();
    let mut st = model.init_state(f64::INFINITY).unwrap();
    for t in [f64::MAX, -m, m, 0.0, -f64::MAX, 1.0] {
        assert!(model.step(&mut st, t).is_finite(), "at {t}");
    }
}
