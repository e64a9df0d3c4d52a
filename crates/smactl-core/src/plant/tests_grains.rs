use super::grains::natural_convection;
use super::tests::{hold, quiet};
use super::*;

const GRAIN_PRESETS: [&str; 3] = ["grains_90c", "grains_90c_wide", "grains_70c"];

#[test]
fn presets_choose_the_family_and_the_preisach_parameters_are_unchanged() {
    for name in PRESETS {
        let p = PlantParams::preset(name).unwrap();
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(PlantParams::from_json(&json).unwrap(), p, "{name}");
        let grains = GRAIN_PRESETS.contains(&name);
        assert_eq!(p.family() == Family::Grains, grains, "{name}");
        // The Preisach family's parameters serialise as before the grains family existed.
        assert_eq!(json.contains("grain_"), grains, "{name}");
        let plant = Plant::preset(name, 1).unwrap();
        assert_eq!(plant.grains().is_some(), grains);
        if let Some(g) = plant.grains() {
            assert_eq!(g.count() as f64, p.grain_count);
            assert_eq!(plant.xi(), 1.0);
        }
    }
    assert_eq!(Family::Grains.name(), "grains");
}

#[test]
fn grain_parameters_are_validated_with_their_names() {
    let err = |p: PlantParams| p.validate().unwrap_err().to_string();
    let mut p = PlantParams::grains_90c();
    p.grain_count = 12.5;
    assert!(err(p).contains("grain_count"));
    p.grain_count = 257.0;
    assert!(err(p).contains("grain_count"));
    let mut p = PlantParams::grains_90c();
    p.grain_width_k = 11.0;
    assert!(err(p).contains("grain_width_k"));
    let mut p = PlantParams::grains_90c();
    p.grain_interaction_k = 9.0;
    assert!(err(p).contains("grain_interaction_k"));
    let mut p = PlantParams::grains_90c();
    p.grain_rate_per_s = -1.0;
    assert!(err(p).contains("grain_rate_per_s"));
    let mut p = PlantParams::flexinol_90c();
    p.grain_rate_per_s = 2.0;
    assert!(err(p).contains("grain_count > 0"));
    assert!(Plant::new(p, 0).is_err());
}

#[test]
fn convection_is_churchill_chu_with_the_tube_factor() {
    let p = PlantParams::grains_90c();
    let h = |dt: f64| natural_convection(&p, p.ambient_c + dt);
    // At the Preisach family's reference excess (80 K) the tube's factor gives its 55 W/m^2K.
    assert!((h(80.0) - 55.0).abs() < 1.5, "{}", h(80.0));
    // Nu tends to 0.36 (0.6^2) as the excess goes to 0; h grows with the excess, not as T^2.
    let k_air = 0.0263 * ((p.ambient_c + KELVIN) / 300.0).powf(0.872);
    let nu0 = h(0.0) * p.diameter_m / (p.convection_factor * k_air);
    assert!((nu0 - 0.36).abs() < 1e-9, "{nu0}");
    assert!(h(10.0) < h(40.0) && h(40.0) < h(110.0));
    assert!(h(-30.0) == natural_convection(&p, p.ambient_c - 30.0) && h(-30.0) > 0.0);
}

#[test]
fn major_loop_spans_the_stroke_with_a_hysteresis_gap() {
    for name in GRAIN_PRESETS {
        let mut plant = Plant::new(quiet(PlantParams::preset(name).unwrap()), 0).unwrap();
        // The 70 C alloy is not quite martensite again at 150 mA (36 C: xi 0.92).
        let low = if name == "grains_70c" { 0.1 } else { 0.15 };
        let cold = hold(&mut plant, low, 40.0);
        let hot = hold(&mut plant, 0.5, 40.0);
        let cooled = hold(&mut plant, low, 40.0);
        assert_eq!((cold.xi, hot.xi, cooled.xi), (1.0, 0.0, 1.0), "{name}");
        let span = cold.strain_true - hot.strain_true;
        assert!((0.038..0.044).contains(&span), "{name}: span {span}");
        assert!(
            (cooled.strain_true - cold.strain_true).abs() < 1e-4,
            "{name}"
        );
        // The same current on the heating and on the cooling branch: different phase.
        let mid = if name == "grains_70c" { 0.26 } else { 0.33 };
        let mut up = Plant::new(quiet(PlantParams::preset(name).unwrap()), 0).unwrap();
        let heating = hold(&mut up, mid, 60.0);
        hold(&mut up, 0.5, 30.0);
        let cooling = hold(&mut up, mid, 60.0);
        assert!(
            heating.xi - cooling.xi > 0.5,
            "{name}: {} {}",
            heating.xi,
            cooling.xi
        );
    }
}

/// Drives the grains of `p` rate-independently through effective temperatures `us` (in steps
/// of at most 0.25 K between the given points), the stress following the spring as in the
/// plant, `sigma = 130 MPa + 42 MPa f + load` (martensite to austenite), the temperature
/// `u + (sigma - sigma_ref) / C`; returns the wire's austenite fraction at each given point.
fn drive(g: &mut Grains, p: &PlantParams, load: f64, us: &[f64]) -> Vec<f64> {
    let mut out = vec![];
    let mut u0 = us[0];
    for &u1 in us {
        let n = ((u1 - u0).abs() / 0.25).ceil().max(1.0) as usize;
        for k in 1..=n {
            let u = u0 + (u1 - u0) * k as f64 / n as f64;
            for _ in 0..4 {
                let sigma = 130e6 + 42e6 * g.austenite() + load;
                let t = u + (sigma - p.sigma_ref_pa) / p.cc_slope_pa_per_k;
                g.advance(p, t, sigma, f64::INFINITY);
            }
        }
        out.push(g.austenite());
        u0 = u1;
    }
    out
}

/// Height of the last ascending branch of `f` (its last two points).
fn height(f: &[f64]) -> f64 {
    f[f.len() - 1] - f[f.len() - 2]
}

/// Minor loops between the same reversal effective temperatures (mid cooling window, mid
/// heating window), comparable in Mayergoyz's sense (each the second cycle after a maximum
/// above them): after two histories, and at +40 MPa (the load step). The Preisach
/// family's kinetics gives the same loop exactly; the grains do not. Measured (rate
/// independent): history 0.0025 / 0.0059 / 0.0006 of the fraction (90c / wide / 70c), load
/// 0.0053 / 0.0060 / 0.0126.
#[test]
fn minor_loops_are_not_congruent() {
    for name in GRAIN_PRESETS {
        let p = PlantParams::preset(name).unwrap();
        let (lo, hi) = (0.5 * (p.ms_c + p.mf_c), 0.5 * (p.as_c + p.af_c));
        let a_us = [20.0, 130.0, lo, hi, lo, hi];
        let b_us = [20.0, 130.0, p.mf_c + 2.0, hi - 2.0, lo, hi, lo, hi];
        let w = Windows::of(&p);
        let mut h = Hysteresis::new(&w, 20.0);
        let pa: Vec<f64> = a_us.iter().map(|&u| h.update(&w, u)).collect();
        let mut h = Hysteresis::new(&w, 20.0);
        let pb: Vec<f64> = b_us.iter().map(|&u| h.update(&w, u)).collect();
        assert!(
            (height(&pa) - height(&pb)).abs() < 1e-12,
            "{name}: Preisach"
        );
        let fa = drive(&mut Grains::new(&p), &p, 0.0, &a_us);
        let fb = drive(&mut Grains::new(&p), &p, 0.0, &b_us);
        let fl = drive(&mut Grains::new(&p), &p, 40e6, &a_us);
        let (by_history, by_load) = (
            (height(&fa) - height(&fb)).abs(),
            (height(&fa) - height(&fl)).abs(),
        );
        assert!(height(&fa) > 0.05, "{name}: a loop at all");
        assert!(by_load > 0.005, "{name}: load {by_load}");
        if name != "grains_70c" {
            assert!(by_history > 0.002, "{name}: history {by_history}");
        }
    }
}

/// Wiping-out is not built in (no memory staircase), but the rate-independent grain ensemble
/// keeps it: a monotone input past an inner loop's maximum erases it (measured: 0, 2.3e-9 and
/// 0 of the fraction, the fixed-point iteration's residue; asserted so that a change shows). The rate limit breaks it in time: after a fast inner
/// loop the wire takes longer to get back (see `rate_limit_holds_and_makes_the_wire_lag`).
#[test]
fn wiping_out_holds_in_the_slow_limit() {
    for name in GRAIN_PRESETS {
        let p = PlantParams::preset(name).unwrap();
        let (lo, hi) = (0.5 * (p.ms_c + p.mf_c), 0.5 * (p.as_c + p.af_c));
        let direct = drive(&mut Grains::new(&p), &p, 0.0, &[20.0, 130.0, lo, hi + 3.0]);
        let inner = drive(
            &mut Grains::new(&p),
            &p,
            0.0,
            &[20.0, 130.0, lo, hi, lo + 3.0, hi + 3.0],
        );
        assert!((direct[3] - inner[5]).abs() < 1e-6, "{name}");
    }
}

#[test]
fn rate_limit_holds_and_makes_the_wire_lag() {
    let p = quiet(PlantParams::grains_90c());
    let fastest = p.grain_rate_per_s * (1.0 + 2.5 * p.grain_rate_rms);
    let mut plant = Plant::new(p, 0).unwrap();
    hold(&mut plant, 0.15, 5.0);
    let mut before: Vec<f64> = (0..MAX_GRAINS)
        .map(|i| plant.grains().unwrap().grain(i))
        .collect();
    let mut most: f64 = 0.0;
    for k in 0..200 {
        // 2 A (the clamp) heats far faster than the grains may transform, then 0 A.
        plant.step(if k < 60 { 2.0 } else { 0.0 }, 0.01);
        let g = plant.grains().unwrap();
        for (i, b) in before.iter_mut().enumerate() {
            most = most.max((g.grain(i) - *b).abs() / 0.01);
            *b = g.grain(i);
        }
    }
    assert!(most <= fastest * (1.0 + 1e-9), "{most} > {fastest}");
    assert!(
        most > 0.5 * p.grain_rate_per_s,
        "the limit was reached: {most}"
    );
    // Without the limit (1000/s) the same pulse contracts the wire further in 0.2 s.
    let pulse = |p: PlantParams| {
        let mut plant = Plant::new(p, 0).unwrap();
        hold(&mut plant, 0.15, 5.0);
        (0..20).map(|_| plant.step(2.0, 0.01)).last().unwrap()
    };
    let mut free = p;
    free.grain_rate_per_s = 1000.0;
    let (limited, unlimited) = (pulse(p), pulse(free));
    assert!(
        limited.xi > unlimited.xi + 0.1,
        "{} {}",
        limited.xi,
        unlimited.xi
    );
}

#[test]
fn latent_heat_is_absorbed_on_heating_and_released_on_cooling() {
    // 20 s at 0.45 A from cold (through the heating transformation), then 20 s at 0.15 A,
    // with the datasheet's latent heat and with none.
    let run = |latent: f64| {
        let p = PlantParams {
            latent_heat_j_per_kg: latent,
            ..quiet(PlantParams::grains_90c())
        };
        let mut plant = Plant::new(p, 0).unwrap();
        (0..1334)
            .map(|k| plant.step(if k < 667 { 0.45 } else { 0.15 }, 0.03))
            .collect::<Vec<_>>()
    };
    let (a, b) = (
        run(PlantParams::grains_90c().latent_heat_j_per_kg),
        run(0.0),
    );
    let (mut absorbed, mut released) = (0.0f64, 0.0f64);
    for (k, (s1, s0)) in a.iter().zip(&b).enumerate() {
        let d = s1.temperature_true_c - s0.temperature_true_c;
        if k < 667 {
            // Heating: forming austenite absorbs heat, the wire is never warmer.
            assert!(d <= 1e-9, "step {k}: {d}");
            absorbed = absorbed.max(-d);
        } else if s1.xi > 0.0 && s0.xi > 0.0 {
            // Cooling (both started austenite): forming martensite releases heat.
            released = released.max(d);
        }
    }
    assert!(absorbed > 3.0, "{absorbed}");
    assert!(released > 3.0, "{released}");
    assert_eq!((a[666].xi, b[666].xi), (0.0, 0.0));
}

#[test]
fn snapshot_restores_bit_for_bit() {
    let currents: Vec<f64> = (0..600)
        .map(|k| 0.33 + 0.08 * (k as f64 * 0.02).sin())
        .collect();
    let mut a = Plant::preset("grains_90c_wide", 5).unwrap();
    a.schedule(
        4.0,
        Disturbance::Cooling {
            factor: TUBE_REMOVED_FACTOR,
            fluctuation_rms: TUBE_REMOVED_FLUCTUATION,
        },
    )
    .unwrap();
    a.schedule(9.0, Disturbance::Load { delta_n: 2.0 }).unwrap();
    a.run(&currents[..300], 0.03);
    let snap = a.snapshot();
    let mut b = Plant::from_snapshot(&snap).unwrap();
    assert_eq!(b, a);
    assert_eq!(b.snapshot(), snap);
    assert_eq!(a.run(&currents[300..], 0.03), b.run(&currents[300..], 0.03));
    // A grain outside [0, 1], or a grains wire without its grains, is refused.
    let v: serde_json::Value = serde_json::from_str(&snap).unwrap();
    let mut bad = v.clone();
    bad["grains"]["austenite"][0] = serde_json::json!(1.5);
    assert!(Plant::from_snapshot(&bad.to_string()).is_err());
    let mut bad = v.clone();
    bad.as_object_mut().unwrap().remove("grains");
    let e = Plant::from_snapshot(&bad.to_string())
        .unwrap_err()
        .to_string();
    assert!(e.contains("grains family"), "{e}");
}

proptest::proptest! {
    #![proptest_config(crate::proptest_cases(32))]
    #[test]
    fn grains_never_panic_and_stay_physical(
        steps in proptest::collection::vec((-3.0f64..3.0, 0.0f64..0.5, 0usize..4), 1..60),
        preset in 0usize..3,
    ) {
        use crate::thermal::{Drive, InputKind};
        let drives = [
            Drive::CURRENT,
            Drive::new(InputKind::Voltage, 0.0),
            Drive::pwm(12.0),
            Drive::new(InputKind::Power, 0.0),
        ];
        let mut plant = Plant::preset(GRAIN_PRESETS[preset], 3).unwrap();
        for (u, dt, d) in steps {
            let s = plant.step_drive(drives[d], u, dt);
            proptest::prop_assert!((0.0..=1.0).contains(&s.xi));
            proptest::prop_assert!(s.temperature_true_c.is_finite() && s.strain_true.is_finite());
            proptest::prop_assert!(s.temperature_true_c > -100.0 && s.temperature_true_c < 1300.0);
        }
        let g = plant.grains().unwrap();
        proptest::prop_assert!((0..g.count()).all(|i| (0.0..=1.0).contains(&g.grain(i))));
    }
}
