use super::*;
use proptest::prelude::*;

pub(super) fn quiet(mut p: PlantParams) -> PlantParams {
    p.strain_noise_rms = 0.0;
    p.strain_quantum = 0.0;
    p.current_noise_rms_a = 0.0;
    p.current_quantum_a = 0.0;
    p.voltage_noise_rms_v = 0.0;
    p.voltage_quantum_v = 0.0;
    p
}

/// Holds `current` for `seconds` in 30 ms steps; returns the last sample.
pub(super) fn hold(plant: &mut Plant, current: f64, seconds: f64) -> PlantSample {
    let n = (seconds / 0.03).round() as usize;
    let mut s = plant.step(current, 0.0);
    for _ in 0..n {
        s = plant.step(current, 0.03);
    }
    s
}

fn windows() -> Windows {
    Windows::of(&PlantParams::flexinol_90c())
}

#[test]
fn presets_are_valid_and_named() {
    for name in PRESETS {
        let p = PlantParams::preset(name).unwrap();
        p.validate().unwrap();
        assert!(Plant::preset(name, 1).is_ok());
    }
    assert_eq!(PlantParams::default(), PlantParams::flexinol_90c());
    let e = PlantParams::preset("nope").unwrap_err().to_string();
    assert!(e.contains("flexinol_90c_thin"), "{e}");
}

#[test]
fn validation_names_the_field() {
    let mut p = PlantParams::flexinol_90c();
    p.diameter_m = -1.0;
    assert!(p.validate().unwrap_err().to_string().contains("diameter_m"));
    let mut p = PlantParams::flexinol_90c();
    p.ms_c = 95.0;
    assert!(p
        .validate()
        .unwrap_err()
        .to_string()
        .contains("ms_c < as_c"));
    let mut p = PlantParams::flexinol_90c();
    p.h_exponent = f64::NAN;
    assert!(p.validate().unwrap_err().to_string().contains("h_exponent"));
    assert!(Plant::new(p, 0).is_err());
}

#[test]
fn params_json_roundtrip_and_rejects_unknown_keys() {
    let p = PlantParams::flexinol_90c_thin();
    let text = serde_json::to_string(&p).unwrap();
    assert_eq!(PlantParams::from_json(&text).unwrap(), p);
    let bad = text.replacen("{", "{\"colour\":1,", 1);
    assert!(PlantParams::from_json(&bad)
        .unwrap_err()
        .to_string()
        .contains("colour"));
}

#[test]
fn default_wire_geometry_matches_the_thesis() {
    let p = PlantParams::flexinol_90c();
    let m_g = p.density_kg_m3 * p.cross_section_m2() * p.length_m * 1e3;
    assert!((m_g - 0.03166).abs() / 0.03166 < 0.05, "mass {m_g} g");
    let tau = p.heat_capacity_j_per_k() / (p.h_ref_w_per_m2_k * p.surface_m2());
    assert!((5.5..7.0).contains(&tau), "tau {tau}");
    // Austenite resistance of 10 cm is Dynalloy's 0.5 ohm/inch.
    let r_a = p.rho_austenite_ohm_m * p.length_m / p.cross_section_m2();
    assert!((r_a - 1.97).abs() < 0.03, "R_A {r_a}");
}

// ---- kinetics ----

#[test]
fn major_loop_is_liang_rogers() {
    let w = windows();
    let mut h = Hysteresis::new(&w, 20.0);
    assert_eq!(h.austenite(), 0.0);
    let mid = 0.5 * (w.as_c + w.af_c);
    assert!((h.update(&w, mid) - 0.5).abs() < 1e-15);
    assert_eq!(h.update(&w, w.af_c + 1.0), 1.0);
    assert_eq!(h.loops(), 0);
    // Cooling from full austenite follows 1 - G_M; nothing happens above M_s.
    assert_eq!(h.update(&w, w.ms_c + 0.5), 1.0);
    let mid_m = 0.5 * (w.ms_c + w.mf_c);
    assert!((h.update(&w, mid_m) - 0.5).abs() < 1e-15);
    assert_eq!(h.update(&w, w.mf_c - 1.0), 0.0);
    assert_eq!(h.loops(), 0);
}

#[test]
fn dead_band_excursions_do_not_ratchet() {
    let w = windows();
    let mut h = Hysteresis::new(&w, 20.0);
    let f_top = h.update(&w, 96.0);
    assert!(f_top > 0.3 && f_top < 0.7);
    // 1000 excursions below the reversal point, all above M_s: nothing may change.
    for k in 0..1000 {
        let low = w.ms_c + 0.1 + (k % 7) as f64;
        let high = 96.0 - 0.001 * (k % 5) as f64;
        assert_eq!(h.update(&w, low), f_top);
        assert_eq!(h.update(&w, high), f_top);
        assert!(h.memory_len() <= 3, "memory grew to {}", h.memory_len());
    }
    // Re-entering the heating branch continues from where it left.
    assert!((h.update(&w, 98.0) - w.heating(98.0).0).abs() < 1e-15);
}

#[test]
fn minor_loops_close_and_wipe_out() {
    let w = windows();
    let mut h = Hysteresis::new(&w, 20.0);
    let f_max = h.update(&w, 98.0);
    let f_start = h.update(&w, 78.0); // first-order descending curve from 98
    assert!(f_start < f_max && f_start > 0.0);
    // A minor loop from 78 up to 95 and back closes exactly at its start point.
    let f_up = h.update(&w, 95.0);
    assert!(f_up > f_start, "{f_up} {f_start}");
    let f_back = h.update(&w, 78.0);
    assert!((f_back - f_start).abs() < 1e-15, "{f_back} {f_start}");
    // Going up to 98 again returns to the first maximum (return-point memory) ...
    assert!((h.update(&w, 98.0) - f_max).abs() < 1e-15);
    // ... and beyond it the memory is wiped: back on the major heating branch.
    assert!((h.update(&w, 100.0) - w.heating(100.0).0).abs() < 1e-15);
    assert_eq!(h.loops(), 0);
}

#[test]
fn first_order_curves_are_scaled_major_branches() {
    let w = windows();
    let mut h = Hysteresis::new(&w, 20.0);
    let a = h.update(&w, 95.0);
    for u in [83.0, 80.0, 76.0, 72.5] {
        let f = h.update(&w, u);
        assert!((f - a * (1.0 - w.cooling(u).0)).abs() < 1e-15);
    }
}

#[test]
fn memory_overflow_is_counted_not_fatal() {
    let w = windows();
    let mut h = Hysteresis::new(&w, 20.0);
    h.update(&w, 101.9);
    // Ever narrower nested loops that cross both windows: more than the memory holds.
    for k in 0..40 {
        let e = 0.2 * k as f64;
        h.update(&w, 72.1 + 0.1 * e);
        h.update(&w, 101.8 - e);
        assert!(h.memory_len() <= MEMORY_CAPACITY);
        assert!((0.0..=1.0).contains(&h.austenite()));
    }
    assert!(h.overflows() > 0);
}

proptest! {
    #[test]
    fn kinetics_bounded_and_saturate(us in proptest::collection::vec(40.0f64..130.0, 1..200)) {
        let w = windows();
        let mut h = Hysteresis::new(&w, 20.0);
        for &u in &us {
            let f = h.update(&w, u);
            prop_assert!((0.0..=1.0).contains(&f));
            if u >= w.af_c { prop_assert_eq!(f, 1.0); prop_assert_eq!(h.loops(), 0); }
            if u <= w.mf_c { prop_assert_eq!(f, 0.0); prop_assert_eq!(h.loops(), 0); }
        }
    }

    #[test]
    fn kinetics_return_point_memory(
        us in proptest::collection::vec(60.0f64..110.0, 1..50),
        start in 60.0f64..110.0,
        depth in 0.0f64..1.0,
        inner in proptest::collection::vec(0.0f64..1.0, 0..20),
    ) {
        let w = windows();
        let mut h = Hysteresis::new(&w, 20.0);
        // Raw dominant extrema, tracked independently of the model: the bound an
        // excursion from `start` may not pass without wiping out `start`'s memory.
        let mut ext: Vec<f64> = Vec::new();
        let (mut cur, mut rising) = (20.0, true);
        for &u in us.iter().chain(std::iter::once(&start)) {
            h.update(&w, u);
            if (rising && u < cur) || (!rising && u > cur) {
                ext.push(cur);
                rising = !rising;
            }
            // The last entry is the opposite kind of extremum, the one before it this kind:
            // passing that one wipes the pair out.
            while ext.len() >= 2 {
                let e = ext[ext.len() - 2];
                if (rising && u >= e) || (!rising && u <= e) {
                    ext.truncate(ext.len() - 2);
                } else {
                    break;
                }
            }
            cur = u;
        }
        let f0 = h.austenite();
        let len0 = h.memory_len();
        // An excursion from `start` back the way the input came, bounded by the previous
        // extremum, with inner wiggles, returning to `start`: the state must be restored.
        let bound = ext.last().copied().unwrap_or(if rising { 20.0 } else { 200.0 });
        let far = start + depth * (bound - start);
        h.update(&w, far);
        for &x in &inner { h.update(&w, far + x * (start - far)); }
        h.update(&w, start);
        prop_assert!((h.austenite() - f0).abs() < 1e-12, "{} vs {}", h.austenite(), f0);
        prop_assert!(h.memory_len() <= len0 + 1);
    }
}

// ---- random numbers ----

// ---- the plant ----

#[test]
fn steady_states_span_the_transformation() {
    let mut cold = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
    let s = hold(&mut cold, 0.15, 60.0);
    assert!((28.0..40.0).contains(&s.temperature_true_c), "{s:?}");
    assert_eq!(s.xi, 1.0);
    assert!((0.04..0.05).contains(&s.strain_true), "{s:?}");
    let mut hot = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
    let s = hold(&mut hot, 0.5, 60.0);
    assert!((115.0..140.0).contains(&s.temperature_true_c), "{s:?}");
    assert_eq!(s.xi, 0.0);
    assert!((0.0..0.006).contains(&s.strain_true), "{s:?}");
    // Contraction of a biased Flexinol wire: 3-4.5 %.
    let stroke = cold.strain_true() - hot.strain_true();
    assert!((0.03..0.045).contains(&stroke), "stroke {stroke}");
    // Stress from the spring stays within Dynalloy's limits.
    assert!(hot.step(0.5, 0.0).stress_pa < 180e6);
}

#[test]
fn full_contraction_below_500ma_and_full_extension_after_cooling() {
    let mut p = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
    let before = hold(&mut p, 0.15, 150.0);
    let s = hold(&mut p, 0.47, 90.0);
    assert_eq!(s.xi, 0.0, "{s:?}");
    let after = hold(&mut p, 0.15, 150.0);
    assert_eq!(after.xi, 1.0);
    assert_eq!(p.hysteresis().loops(), 0);
    assert!((after.strain_true - before.strain_true).abs() < 1e-9);
    assert!((after.temperature_true_c - before.temperature_true_c).abs() < 1e-6);
}

/// Temperature at which xi crosses 0.5 on a staircase of steady states.
fn crossing(levels: &[(f64, f64)]) -> f64 {
    for w in levels.windows(2) {
        let ((t0, x0), (t1, x1)) = (w[0], w[1]);
        if (x0 - 0.5) * (x1 - 0.5) <= 0.0 && x0 != x1 {
            return t0 + (0.5 - x0) * (t1 - t0) / (x1 - x0);
        }
    }
    f64::NAN
}

#[test]
fn steady_state_branches_show_the_hysteresis_gap() {
    let mut params = quiet(PlantParams::flexinol_90c());
    params.max_substep_s = 5e-3;
    let mut p = Plant::new(params, 0).unwrap();
    let currents: Vec<f64> = (0..=70).map(|k| 0.15 + 0.005 * k as f64).collect();
    let mut up = Vec::new();
    for &i in &currents {
        let s = hold(&mut p, i, 40.0);
        up.push((s.temperature_true_c, s.xi));
    }
    let mut down = Vec::new();
    for &i in currents.iter().rev() {
        let s = hold(&mut p, i, 40.0);
        down.push((s.temperature_true_c, s.xi));
    }
    let (th, tc) = (crossing(&up), crossing(&down));
    let gap = th - tc;
    assert!((10.0..25.0).contains(&gap), "heating {th} cooling {tc}");
    assert_eq!(up.last().unwrap().1, 0.0);
    assert_eq!(down.last().unwrap().1, 1.0);
}

/// Heats along the major heating branch until xi < 0.5, then steps the current down by
/// 10 mA: the wire now sits in the dead band below a heating reversal.
fn into_dead_band(p: &mut Plant) -> f64 {
    let mut i = 0.15;
    hold(p, i, 30.0);
    while p.xi() > 0.5 {
        i += 0.005;
        hold(p, i, 20.0);
    }
    i -= 0.01;
    hold(p, i, 60.0);
    i
}

#[test]
fn plant_dead_band_oscillations_leave_xi_and_strain_unchanged() {
    let mut p = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
    let i = into_dead_band(&mut p);
    let xi0 = p.xi();
    assert!(xi0 > 0.05 && xi0 < 0.5, "{xi0}");
    let strain0 = p.strain_true();
    // 1000 small current oscillations (+-5 mA, 1 s period) inside the dead band.
    for _ in 0..1000 {
        hold(&mut p, i + 0.005, 0.48);
        hold(&mut p, i - 0.005, 0.48);
    }
    hold(&mut p, i, 120.0);
    assert_eq!(p.xi(), xi0);
    assert!((p.strain_true() - strain0).abs() < 1e-9);
}

#[test]
fn plant_minor_loop_returns_to_its_start_point() {
    let params = quiet(PlantParams::flexinol_90c());
    // Both wires: full contraction, then cooling to the middle of the cooling branch.
    let mut a = Plant::new(params, 0).unwrap();
    hold(&mut a, 0.5, 40.0);
    let mut i = 0.5;
    while a.xi() < 0.5 {
        i -= 0.005;
        hold(&mut a, i, 20.0);
    }
    let mut b = a.clone();
    // One wire makes a minor loop: heated into the heating window, then back.
    let top = hold(&mut b, i + 0.09, 30.0);
    assert!(b.xi() < a.xi() - 0.05, "loop too small: {top:?}");
    hold(&mut b, i, 400.0);
    hold(&mut a, i, 430.0);
    assert!((a.xi() - b.xi()).abs() < 1e-6, "{} {}", a.xi(), b.xi());
    assert!((a.strain_true() - b.strain_true()).abs() < 1e-7);
}

#[test]
fn non_finite_current_is_zero_and_flagged() {
    let mut a = Plant::new(PlantParams::flexinol_90c(), 3).unwrap();
    let mut b = a.clone();
    hold(&mut a, 0.4, 5.0);
    hold(&mut b, 0.4, 5.0);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let sa = a.step(bad, 0.03);
        let sb = b.step(0.0, 0.03);
        assert!(sa.input_fault && !sb.input_fault);
        assert_eq!(sa.current_true_a, 0.0);
        assert_eq!(sa.temperature_true_c, sb.temperature_true_c);
        assert_eq!(sa.strain, sb.strain);
    }
    let s = a.step(50.0, 0.03);
    assert!(s.input_fault && s.current_true_a == a.params().max_current_a);
    let t_before = a.time();
    let s = a.step(0.3, f64::NAN);
    assert!(s.input_fault && s.t == t_before);
    assert!(a.step(0.3, -1.0).input_fault);
}

#[test]
fn deterministic_by_seed_and_snapshot_restores_bit_for_bit() {
    let currents: Vec<f64> = (0..600)
        .map(|k| 0.3 + 0.2 * (k as f64 * 0.013).sin())
        .collect();
    let mut a = Plant::new(PlantParams::flexinol_90c(), 42).unwrap();
    let mut b = Plant::new(PlantParams::flexinol_90c(), 42).unwrap();
    let mut c = Plant::new(PlantParams::flexinol_90c(), 43).unwrap();
    a.schedule(
        5.0,
        Disturbance::Cooling {
            factor: TUBE_REMOVED_FACTOR,
            fluctuation_rms: TUBE_REMOVED_FLUCTUATION,
        },
    )
    .unwrap();
    b.schedule(
        5.0,
        Disturbance::Cooling {
            factor: TUBE_REMOVED_FACTOR,
            fluctuation_rms: TUBE_REMOVED_FLUCTUATION,
        },
    )
    .unwrap();
    let ra = a.run(&currents[..300], 0.03);
    let rb = b.run(&currents[..300], 0.03);
    let rc = c.run(&currents[..300], 0.03);
    assert_eq!(ra, rb);
    assert_ne!(ra.last().unwrap().strain, rc.last().unwrap().strain);
    let snap = a.snapshot();
    let mut restored = Plant::from_snapshot(&snap).unwrap();
    assert_eq!(restored, a);
    let ta = a.run(&currents[300..], 0.03);
    let tr = restored.run(&currents[300..], 0.03);
    assert_eq!(ta, tr);
    assert!(Plant::from_snapshot(&snap.replace("\"format\":1", "\"format\":9")).is_err());
    assert!(Plant::from_snapshot("{}").is_err());
}

#[test]
fn run_equals_repeated_steps() {
    let currents = [0.2, 0.45, f64::NAN, 0.5, 0.1];
    let mut a = Plant::new(PlantParams::flexinol_90c(), 9).unwrap();
    let mut b = a.clone();
    let ra = a.run(&currents, 0.03);
    let rb: Vec<_> = currents.iter().map(|&i| b.step(i, 0.03)).collect();
    assert_eq!(ra, rb);
}

#[test]
fn measurement_noise_and_quantisation_are_as_documented() {
    let mut p = Plant::new(PlantParams::flexinol_90c(), 5).unwrap();
    hold(&mut p, 0.15, 60.0);
    let q = p.params().strain_quantum;
    let n = 20_000;
    let mut sq = 0.0;
    for _ in 0..n {
        let s = p.step(0.15, 0.0);
        let k = s.strain / q;
        assert!((k - k.round()).abs() < 1e-6, "not quantised: {}", s.strain);
        sq += (s.strain - s.strain_true).powi(2);
        let r = s.voltage_v / s.current_a;
        assert!((r - s.resistance_true_ohm).abs() < 0.05);
    }
    let rms = (sq / n as f64).sqrt();
    // 4e-4 of noise plus the uniform quantisation error q / sqrt(12).
    let expected = (4e-4f64.powi(2) + q * q / 12.0).sqrt();
    assert!((rms - expected).abs() / expected < 0.05, "rms {rms}");
}

#[test]
fn latent_heat_slows_the_transformation() {
    let base = quiet(PlantParams::flexinol_90c());
    let mut none = base;
    none.latent_heat_j_per_kg = 0.0;
    let time_to_half = |params: PlantParams| {
        let mut p = Plant::new(params, 0).unwrap();
        let mut t = 0.0;
        while p.xi() > 0.5 && t < 60.0 {
            p.step(0.5, 0.03);
            t += 0.03;
        }
        t
    };
    let (with, without) = (time_to_half(base), time_to_half(none));
    assert!(with > without + 0.2, "{with} {without}");
}

#[test]
fn resistance_depends_on_phase_and_temperature() {
    let mut p = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
    let cold = hold(&mut p, 0.15, 60.0);
    let warm = hold(&mut p, 0.3, 60.0);
    let hot = hold(&mut p, 0.5, 60.0);
    assert!(warm.resistance_true_ohm > cold.resistance_true_ohm); // temperature, same phase
    assert!(hot.resistance_true_ohm < warm.resistance_true_ohm * 0.92); // phase and length
    assert!((hot.voltage_v / hot.current_a - hot.resistance_true_ohm).abs() < 1e-12);
}

#[test]
fn cooling_and_load_disturbances_act() {
    let params = quiet(PlantParams::flexinol_90c());
    let mut a = Plant::new(params, 0).unwrap();
    let mut b = Plant::new(params, 0).unwrap();
    b.schedule(
        10.0,
        Disturbance::Cooling {
            factor: 2.0,
            fluctuation_rms: 0.0,
        },
    )
    .unwrap();
    b.schedule(10.0, Disturbance::Load { delta_n: 1.0 })
        .unwrap();
    let sa = hold(&mut a, 0.3, 60.0);
    let sb = hold(&mut b, 0.3, 60.0);
    assert!(
        sb.temperature_true_c < sa.temperature_true_c - 10.0,
        "{sa:?} {sb:?}"
    );
    assert_eq!(sb.cooling_factor, 2.0);
    assert!((b.spring_force_n() - params.spring_force_n - 1.0).abs() < 1e-12);
    // More spring force: more stress, a longer martensitic wire.
    assert!(sb.stress_pa > sa.stress_pa + 15e6);
    assert!(sb.strain_true > sa.strain_true + 3e-4);
    // Fluctuation: the multiplier wanders around its mean.
    let mut c = Plant::new(params, 1).unwrap();
    c.apply(Disturbance::Cooling {
        factor: TUBE_REMOVED_FACTOR,
        fluctuation_rms: TUBE_REMOVED_FLUCTUATION,
    })
    .unwrap();
    let ks: Vec<f64> = (0..4000)
        .map(|_| c.step(0.3, 0.03).cooling_factor)
        .collect();
    let mean = ks.iter().sum::<f64>() / ks.len() as f64;
    let spread = ks.iter().fold(0.0f64, |m, k| m.max((k - mean).abs()));
    assert!(
        (mean - TUBE_REMOVED_FACTOR).abs() < 0.2 && spread > 0.05,
        "{mean} {spread}"
    );
    assert!(c
        .apply(Disturbance::Cooling {
            factor: -1.0,
            fluctuation_rms: 0.0
        })
        .is_err());
    assert!(c
        .schedule(f64::NAN, Disturbance::Load { delta_n: 1.0 })
        .is_err());
}

#[test]
fn presets_move_the_transformation() {
    let steady_xi = |params: PlantParams, i: f64| {
        let mut p = Plant::new(quiet(params), 0).unwrap();
        hold(&mut p, i, 60.0).xi
    };
    // The thin wire transforms at about half the current.
    assert_eq!(steady_xi(PlantParams::flexinol_90c_thin(), 0.1), 1.0);
    assert_eq!(steady_xi(PlantParams::flexinol_90c_thin(), 0.3), 0.0);
    // +10 K: the default's full contraction at 0.43 A is not full any more, and 0.40 A,
    // past the default's mid transformation, is short of the shifted one's.
    assert_eq!(steady_xi(PlantParams::flexinol_90c(), 0.43), 0.0);
    assert!(steady_xi(PlantParams::flexinol_90c_plus10k(), 0.43) > 0.1);
    assert!(steady_xi(PlantParams::flexinol_90c(), 0.40) < 0.4);
    assert!(steady_xi(PlantParams::flexinol_90c_plus10k(), 0.40) > 0.5);
    // Thermal parameters 10 % off: cooler at the same current.
    let t = |params: PlantParams| {
        let mut p = Plant::new(quiet(params), 0).unwrap();
        hold(&mut p, 0.3, 60.0).temperature_true_c
    };
    assert!(t(PlantParams::flexinol_90c_thermal10()) < t(PlantParams::flexinol_90c()) - 2.0);
}

#[test]
fn stress_partials_match_finite_differences() {
    let p = Plant::new(PlantParams::flexinol_90c(), 0).unwrap();
    for (f, t) in [(0.1, 40.0), (0.5, 90.0), (0.9, 120.0)] {
        let s = p.stress(f, t);
        let h = 1e-6;
        let fd_f = (p.stress(f + h, t).sigma - p.stress(f - h, t).sigma) / (2.0 * h);
        let fd_t = (p.stress(f, t + h).sigma - p.stress(f, t - h).sigma) / (2.0 * h);
        assert!(
            (fd_f - s.d_df).abs() < 1e-6 * s.d_df.abs(),
            "{fd_f} {}",
            s.d_df
        );
        assert!(
            (fd_t - s.d_dt).abs() < 1e-4 * s.d_dt.abs().max(1.0),
            "{fd_t} {}",
            s.d_dt
        );
    }
}

#[test]
fn starts_self_consistent_when_the_ambient_is_inside_the_window() {
    let mut params = quiet(PlantParams::flexinol_90c());
    params.ambient_c = 96.0;
    let p = Plant::new(params, 0).unwrap();
    let f = p.hysteresis().austenite();
    assert!(f > 0.0 && f < 1.0);
    let u = p.effective_temperature(f, 96.0);
    assert!((u - p.hysteresis().input()).abs() < 1e-9);
    assert!((Windows::of(&params).heating(u).0 - f).abs() < 1e-9);
}

proptest! {
    #![proptest_config(crate::proptest_cases(64))]
    #[test]
    fn plant_never_panics_and_stays_bounded(
        steps in proptest::collection::vec((proptest::num::f64::ANY, proptest::num::f64::ANY), 1..40),
        seed in any::<u64>(),
    ) {
        let mut params = PlantParams::flexinol_90c();
        params.max_substep_s = 0.01; // keep 60 s steps affordable
        let mut p = Plant::new(params, seed).unwrap();
        let mut twin = p.clone();
        for &(i, dt) in &steps {
            let dt = if dt.is_finite() { dt % 2.0 } else { dt };
            let s = p.step(i, dt);
            prop_assert_eq!(s, twin.step(i, dt));
            prop_assert!((0.0..=1.0).contains(&s.xi));
            prop_assert!(s.temperature_true_c.is_finite());
            prop_assert!(s.temperature_true_c >= TEMPERATURE_RANGE_C.0 && s.temperature_true_c <= TEMPERATURE_RANGE_C.1);
            prop_assert!(s.strain_true.is_finite() && s.strain_true > -0.01 && s.strain_true < 0.1);
            prop_assert!(s.strain.is_finite() && s.voltage_v.is_finite() && s.current_a.is_finite());
            prop_assert!(s.resistance_true_ohm > 0.0 && s.resistance_true_ohm.is_finite());
            prop_assert!(s.current_true_a.abs() <= params.max_current_a);
            prop_assert_eq!(s.input_fault, !(i.is_finite() && i.abs() <= params.max_current_a && dt.is_finite() && dt >= 0.0));
        }
    }

    #[test]
    fn physical_currents_keep_physical_temperatures(
        currents in proptest::collection::vec(0.0f64..0.6, 1..300),
    ) {
        let mut p = Plant::new(quiet(PlantParams::flexinol_90c()), 0).unwrap();
        for &i in &currents {
            let s = p.step(i, 0.03);
            prop_assert!(s.temperature_true_c >= 21.0 - 1e-9 && s.temperature_true_c < 140.0);
            prop_assert!(s.strain_true > 0.0 && s.strain_true < 0.05);
            prop_assert!(!s.input_fault);
        }
    }
}

mod drives {
    use super::*;
    use crate::thermal::{Drive, InputKind};

    fn run(drive: Drive, u: f64, steps: usize) -> (Plant, PlantSample) {
        let mut p = Plant::new(quiet(PlantParams::flexinol_90c()), 3).unwrap();
        let mut s = p.step_drive(drive, u, 0.0);
        for _ in 0..steps {
            s = p.step_drive(drive, u, 0.03);
        }
        (p, s)
    }

    #[test]
    fn current_drive_is_step_bit_for_bit() {
        let mut a = Plant::preset("flexinol_90c", 9).unwrap();
        let mut b = a.clone();
        for k in 0..500 {
            let i = 0.15 + 0.35 * ((k as f64) * 0.01).sin().abs();
            assert_eq!(a.step(i, 0.03), b.step_drive(Drive::CURRENT, i, 0.03));
        }
        assert_eq!(a.snapshot(), b.snapshot());
        assert!(!a.snapshot().contains("drive"));
    }

    #[test]
    fn pwm_heats_with_d_vs2_over_the_wires_own_resistance() {
        // Duty D of 4 V (below the supply's current limit): the same heat as the current sqrt(D) Vs / R at every substep, so the
        // wire settles where a current source of that equivalent current would with R fixed;
        // the plant's R moves with the phase, so compare against the power balance itself.
        let (p, s) = run(Drive::pwm(4.0), 0.036, 4000);
        let r = s.resistance_true_ohm;
        assert!(
            (s.voltage_v / s.current_a - r).abs() < 1e-9 * r,
            "V/I is the resistance"
        );
        assert!(
            (s.voltage_v - 0.036 * 4.0).abs() < 1e-12,
            "average voltage D Vs"
        );
        let power = 0.036 * 16.0 / r;
        let i_eq = (power / r).sqrt();
        let (_, c) = run(Drive::CURRENT, i_eq, 4000);
        assert!(
            (c.temperature_true_c - s.temperature_true_c).abs() < 0.5,
            "{} {}",
            c.temperature_true_c,
            s.temperature_true_c
        );
        assert!(s.temperature_true_c > 60.0 && p.temperature_c() == s.temperature_true_c);
        // A voltage V is V^2 / R; a power is itself.
        let (_, v) = run(Drive::new(InputKind::Voltage, 0.0), i_eq * r, 4000);
        assert!((v.temperature_true_c - s.temperature_true_c).abs() < 0.5);
        let (_, w) = run(Drive::new(InputKind::Power, 0.0), power, 4000);
        assert!((w.temperature_true_c - s.temperature_true_c).abs() < 0.5);
    }

    #[test]
    fn out_of_range_inputs_are_clamped_and_flagged() {
        let mut p = Plant::preset("flexinol_90c", 1).unwrap();
        let d = Drive::pwm(12.0);
        assert!(p.step_drive(d, 1.5, 0.03).input_fault);
        assert!(p.step_drive(d, -0.1, 0.03).input_fault);
        assert!(p.step_drive(d, f64::NAN, 0.03).input_fault);
        assert!(!p.step_drive(d, 0.3, 0.03).input_fault);
        let power = Drive::new(InputKind::Power, 0.0);
        assert!(p.step_drive(power, -1.0, 0.03).input_fault);
        // The supply's current limit: a full duty of 12 V into ~2.4 ohm would be 5 A.
        let s = p.step_drive(d, 1.0, 0.03);
        assert!(
            s.current_true_a <= p.params().max_current_a + 1e-12,
            "{s:?}"
        );
        // A snapshot keeps the drive; a restored plant goes on bit for bit.
        let text = p.snapshot();
        assert!(
            text.contains(r#""drive":{"kind":"pwm","supply_v":12.0"#),
            "{text}"
        );
        let mut q = Plant::from_snapshot(&text).unwrap();
        assert_eq!(p.step_drive(d, 0.2, 0.03), q.step_drive(d, 0.2, 0.03));
    }

    proptest! {
        #![proptest_config(crate::proptest_cases(32))]
        #[test]
        fn any_drive_never_panics_and_stays_physical(
            kind in 0usize..4, u in -2.0f64..2.0, supply in 1.0f64..48.0, dt in 0.0f64..0.2,
        ) {
            let kind = [InputKind::Current, InputKind::Voltage, InputKind::Pwm, InputKind::Power][kind];
            let d = Drive::new(kind, supply);
            let mut p = Plant::preset("flexinol_90c", 2).unwrap();
            for _ in 0..20 {
                let s = p.step_drive(d, u, dt);
                prop_assert!(s.temperature_true_c.is_finite() && s.strain.is_finite());
                prop_assert!(s.current_true_a.abs() <= p.params().max_current_a + 1e-9);
            }
        }
    }
}
