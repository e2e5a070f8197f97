//! `certify` over a parameter box and `design`, run as a user would: the `[uncertainty]`
//! interval keys, their exit-2 lines, the `robust` JSON object, and the pipeline
//! `design --out g.toml && certify g.toml --json && simulate g.toml`.

use flexarm::scenario::Scenario;
use flexarm::stability::design::DesignOptions;
use flexarm::stability::robust::ROBUST_TOLERANCE;

use crate::cli::{assert_bad_input, flexarm, scratch, stderr};

/// fig5 (the default arm, h = 0) with `extra` appended to its `[uncertainty]` table.
fn fig5_with(extra: &str) -> String {
    let mut text = Scenario::built_in("fig5").unwrap().to_toml();
    text.push_str("\n[uncertainty]\n");
    text.push_str(extra);
    text
}

/// The README box: ±20 % on EI and c, I_p in [0.04, 0.07].
const README_BOX: &str = "inertia = [0.04, 0.07]\nelastic = [0.64, 0.96]\nstiffness = [1.6, 2.4]\n";

#[test]
fn bad_intervals_exit_2_with_one_line_naming_the_key() {
    for (extra, key, what) in [
        ("stiffness = [2.4, 1.6]\n", "uncertainty.stiffness", "exceeds the upper bound"),
        ("elastic = [0.9, 1.0]\n", "uncertainty.elastic", "outside the interval"),
        ("inertia = [0.0, 0.07]\n", "uncertainty.inertia", "must be > 0"),
        ("length = [-0.5, 0.6]\n", "uncertainty.length", "must be > 0"),
        ("damping = [-0.1, 0.6]\n", "uncertainty.damping", ">= 0"),
    ] {
        let path = scratch(&format!("bad-{}.toml", key.replace('.', "-")), &fig5_with(extra));
        let o = flexarm(&["certify", path.to_str().unwrap()], None);
        assert_bad_input(&o, &[key, what]);
    }
}

#[test]
fn certify_json_carries_the_robust_object_and_text_says_it() {
    let path = scratch("robust.toml", &fig5_with(README_BOX));
    let o = flexarm(&["certify", path.to_str().unwrap(), "--json"], None);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &v["robust"];
    assert_eq!(r["certified"], true);
    assert!(r["reason"].is_null());
    let rate = r["rate"].as_f64().unwrap();
    let cells = r["cells"].as_array().unwrap();
    assert!(!cells.is_empty());
    for cell in cells {
        for key in ["box", "center", "p", "rate", "gain", "v_inf", "region"] {
            assert!(cell.get(key).is_some(), "cell lacks {key}: {cell}");
        }
        let b = cell["box"].as_object().unwrap();
        assert_eq!(b.keys().collect::<Vec<_>>(), ["elastic", "inertia", "stiffness"]);
        assert!(cell["rate"].as_f64().unwrap() >= rate);
    }
    for key in ["inertia", "damping", "elastic", "stiffness", "length"] {
        assert!(r["worst_plant"][key].is_f64(), "worst_plant lacks {key}");
    }
    // The rate is the worst corner's own decay (h = 0: the tight rate is the nominal decay
    // 2·min(a1/2, ...) of the plant), within the branch-and-bound tolerance.
    let corner = flexarm::model::Segment::new(flexarm::model::SegmentParams {
        inertia_density: 0.04,
        elastic: 0.96,
        stiffness: 1.6,
        ..Default::default()
    })
    .unwrap();
    let decay = crate::common::loop_decay(&corner, 20.0, 8.0);
    assert!(
        rate <= 2.0 * decay * (1.0 + 1e-9) && rate >= (1.0 - ROBUST_TOLERANCE) * 2.0 * decay,
        "{rate} vs {}",
        2.0 * decay
    );
    let plain = flexarm(&["certify", "fig5", "--json"], None);
    let v: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    assert!(v.get("robust").is_none(), "no intervals, no robust object");
    let text = flexarm(&["certify", path.to_str().unwrap()], None);
    let out = String::from_utf8_lossy(&text.stdout);
    assert!(out.contains("robust (every plant in the parameter box): certified"), "{out}");
}

#[test]
fn design_out_certify_simulate_is_a_pipeline() {
    let path = scratch("design-in.toml", &fig5_with(README_BOX));
    let out = path.with_file_name("g.toml");
    let o =
        flexarm(&["design", path.to_str().unwrap(), "--rate", "20", "--json", "--out", out.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (k1, k2) = (v["k1"][0][0].as_f64().unwrap(), v["k2"][0][0].as_f64().unwrap());
    assert_eq!(v["k1"].as_array().unwrap().len(), 2);
    assert!(k1 > 0.0 && v["rate"].as_f64().unwrap() >= 20.0);
    assert_eq!(v["certificate"]["certified"], true);
    // The tuning rules, checked at the designed gains (h = 0: k2 >= (R I_hi - b)/c*_lo).
    let rules = &v["rules"];
    assert_eq!(rules["holds_for"], "continuous unsaturated loop");
    assert_eq!(rules["satisfied"], true);
    assert!((rules["k2_min"].as_f64().unwrap() - (20.0 * 0.07 - 0.5) / (0.5 * 0.64 / 2.4)).abs() < 1e-9);
    assert!(rules["k1_min"].as_f64().unwrap() <= k1 && k2 <= rules["k2_max"].as_f64().unwrap());
    let text = flexarm(&["design", path.to_str().unwrap(), "--rate", "20"], None);
    let said = String::from_utf8_lossy(&text.stdout);
    assert!(
        said.contains("tuning rules for rate 20 (continuous unsaturated loop") && said.contains("satisfy them"),
        "{said}"
    );
    let c = flexarm(&["certify", out.to_str().unwrap(), "--json"], None);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    let cv: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    assert_eq!(cv["k1"].as_f64().unwrap(), k1);
    assert_eq!(cv["k2"].as_f64().unwrap(), k2);
    // `certify` searches to its tolerance, design until the rate it was asked for.
    assert!(
        cv["robust"]["certified"] == true && cv["robust"]["rate"].as_f64().unwrap() >= (1.0 - ROBUST_TOLERANCE) * 20.0
    );
    let s = flexarm(&["simulate", out.to_str().unwrap(), "--quiet"], None);
    assert_eq!(s.status.code(), Some(0), "{}", stderr(&s));
    assert!(s.stdout.len() > 1000);
    // Beyond reach: exit 2 with the largest certifiable rate.
    let o = flexarm(&["design", path.to_str().unwrap(), "--rate", "500", "--k1-max", "50", "--k2-max", "5"], None);
    assert_bad_input(&o, &["no gains with k1 <= 50 and k2 <= 5 certify rate 500", "the largest certifiable rate is"]);
}

#[test]
fn designed_gains_certify_the_rate_and_3_percent_less_k1_cannot_for_any_k2() {
    let scenario = Scenario::parse(&fig5_with(README_BOX), flexarm::scenario::Format::Toml).unwrap();
    // Rate 20 needs feedback stiffness: with k1 = 0 the softest corner decays at most at
    // 2·sqrt(EI*/I_p) ≈ 13 with the best damping.
    let (rate, k1_max, k2_max) = (20.0, 200.0, 100.0);
    let t = std::time::Instant::now();
    let d = scenario.design(&DesignOptions::new(rate, k1_max, k2_max)).unwrap().unwrap();
    eprintln!("designed k1 = {}, k2 = {}, rate {} in {:?}", d.k1, d.k2, d.rate, t.elapsed());
    let again = scenario.with_gains(d.k1, d.k2).robust_certificate_at_least(rate).unwrap();
    assert!(again.certified && again.rate >= rate);
    let lower = 0.97 * d.k1;
    for j in 0..=400 {
        let k2 = k2_max * j as f64 / 400.0;
        let c = scenario.with_gains(lower, k2).robust_certificate_at_least(rate).unwrap();
        assert!(!(c.certified && c.rate >= rate), "k1 = {lower}, k2 = {k2} certifies {}", c.rate);
    }
    // The open loop of the default arm is stable: a low rate needs no stiffness at all.
    let open = scenario.design(&DesignOptions::new(5.0, k1_max, k2_max)).unwrap().unwrap();
    assert!(open.k1 == 0.0 && open.rate >= 5.0);
}

/// fig5 (h = 0) with `line` added to its `[controller]` table.
fn fig5_controller_with(line: &str) -> Scenario {
    let text =
        Scenario::built_in("fig5").unwrap().to_toml().replace("[controller]\n", &format!("[controller]\n{line}\n"));
    Scenario::parse(&text, flexarm::scenario::Format::Toml).unwrap()
}

#[test]
fn design_covers_a_sampled_loop_without_intervals_and_refuses_one_with_intervals_with_the_reason() {
    use crate::common::{held_loop_phi, spectral_radius};
    let (rate, period) = (5.0, 0.002);
    let sampled = fig5_controller_with(&format!("sample_period = {period}"));
    let d = sampled
        .design(&DesignOptions::new(rate, 200.0, 100.0))
        .unwrap()
        .expect("the loop certificate covers the held loop");
    assert!(d.certificate.certified && d.rate >= rate && d.certificate.cells.len() == 1, "{d:?}");
    // Independent necessary condition: a V-rate R of the held loop needs its one-period map
    // to contract the state by e^(−RT/2), i.e. −2 ln ρ(Φ_T)/T ≥ R (Φ_T by RK4 here).
    let arm = sampled.prepare().unwrap().arm;
    let c = flexarm::stability::PlantCoefficients::of(&arm.segments()[0]);
    let rho = spectral_radius(&held_loop_phi(&c, d.k1, d.k2, period, 2000));
    assert!(-2.0 * rho.ln() / period >= rate * (1.0 - 1e-9), "rho = {rho}, gains ({}, {})", d.k1, d.k2);
    // The same loop over a box with intervals: no gains can be certified, and the reason says why.
    let mut with_box = sampled.clone();
    with_box.uncertainty =
        Scenario::parse(&fig5_with(README_BOX), flexarm::scenario::Format::Toml).unwrap().uncertainty;
    let e = with_box.design(&DesignOptions::new(rate, 200.0, 100.0)).unwrap_err();
    assert!(e.key == "controller" && e.message.contains("sampled loop"), "{e:?}");
    let saturated = fig5_controller_with("torque_limit = 50.0");
    let d = saturated
        .design(&DesignOptions::new(rate, 200.0, 100.0))
        .unwrap()
        .expect("the loop certificate covers the clamped loop");
    assert!(d.certificate.certified && d.rate >= rate);
}
