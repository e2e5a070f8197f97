//! Gain design against independent references: closed-form decay rates of the box's
//! plants (h = 0), scans of the gains the design did not choose, and the CLI pipeline
//! `design --out g.toml && certify g.toml --json && simulate g.toml` for a non-uniform arm.

use flexarm::control::Gains;
use flexarm::model::{NoH, ParameterBox, Segment, SegmentParams};
use flexarm::prelude::*;
use flexarm::scenario::{Format, Scenario};
use flexarm::stability::design::DesignOptions;
use flexarm::stability::robust::ROBUST_TOLERANCE;
use flexarm::stability::{LoopUncertainty, RobustCertifier};

use crate::cli::{assert_bad_input, flexarm, scratch, stderr};

/// The README box: ±20 % on EI and c, I_p in [0.04, 0.07].
const README_BOX: &str = "inertia = [0.04, 0.07]\nelastic = [0.64, 0.96]\nstiffness = [1.6, 2.4]\n";

/// The V-rate of one segment's loop with `h = 0` (the per-plant tight rate there):
/// `2·(−max Re λ)` of `[[0, 1], [−a0, −a1]]`, `a0 = (EI* + c*k1)/I_p`, `a1 = (b + c*k2)/I_p`.
fn decay_rate(p: SegmentParams, k1: f64, k2: f64) -> f64 {
    2.0 * crate::common::loop_decay(&Segment::new(p).unwrap(), k1, k2)
}

/// The lowest [`decay_rate`] over a grid of `steps` points per interval of the README box
/// around `nominal` (length and damping exact).
fn readme_grid_min(nominal: SegmentParams, k1: f64, k2: f64, steps: usize) -> f64 {
    let at = |lo: f64, hi: f64, j: usize| lo + (hi - lo) * j as f64 / (steps - 1) as f64;
    let mut worst = f64::INFINITY;
    for a in 0..steps {
        for b in 0..steps {
            for c in 0..steps {
                let p = SegmentParams {
                    inertia_density: at(0.04, 0.07, a),
                    elastic: at(0.64, 0.96, b),
                    stiffness: at(1.6, 2.4, c),
                    ..nominal
                };
                worst = worst.min(decay_rate(p, k1, k2));
            }
        }
    }
    worst
}

#[test]
fn with_a_required_rate_between_the_bounds_the_branch_and_bound_splits_on_until_it_certifies_it() {
    let arm = Arm::paper(2).unwrap();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    // Gains at which the search to its tolerance stops visibly below the lowest plant's rate.
    let (k1, k2) = (40.0, 5.0);
    let law = PdFeedforward::new(&arm, k1, k2, &target, &NoH).unwrap();
    let plants = ParameterBox::new(Some([0.04, 0.07]), None, Some([0.64, 0.96]), Some([1.6, 2.4]), None).unwrap();
    let certifier = || RobustCertifier::new(&arm, &NoH, &law, LoopUncertainty::model(), plants).unwrap();
    // Independent: the lowest per-plant rate of the box, on a grid (corners included).
    let lowest = readme_grid_min(arm.segments()[0].params(), k1, k2, 7);
    let full = certifier().certify().unwrap();
    assert!(full.certified && full.rate <= lowest * (1.0 + 1e-9), "{} vs {lowest}", full.rate);
    // A required rate above what the search stops at by its tolerance, below every plant's
    // own: it matters, and splitting on certifies it.
    let required = full.rate + 0.5 * ((1.0 - 1e-3) * lowest - full.rate);
    assert!(required > full.rate * (1.0 + 1e-4), "the case must lie between the bounds: {} vs {lowest}", full.rate);
    let asked = certifier().required_rate(required).certify().unwrap();
    assert!(asked.certified && asked.rate >= required && asked.rate <= lowest, "{asked:?}");
    assert!(asked.cells_examined > full.cells_examined);
    // Within a small budget it cannot: "undecided", never a pass below the rate asked for.
    let small = certifier().required_rate(required).max_cells(full.cells_examined + 1).certify().unwrap();
    assert!(!small.certified && small.reason.as_deref().is_some_and(|r| r.starts_with("undecided after")), "{small:?}");
}

/// fig5 (h = 0) with the README box, segment 0 (the base) `base_length` long and segment 1
/// `tip_length`: non-uniform when they differ.
fn two_lengths(base_length: f64, tip_length: f64) -> String {
    let mut text = Scenario::built_in("fig5").unwrap().to_toml();
    text.push_str(&format!("\n[[segment]]\nlength = {base_length}\n\n[[segment]]\nlength = {tip_length}\n"));
    text.push_str("\n[uncertainty]\n");
    text.push_str(README_BOX);
    text
}

#[test]
fn a_non_uniform_arm_gets_a_pair_per_segment_that_certifies_and_3_percent_less_largest_k1_cannot() {
    let scenario = Scenario::parse(&two_lengths(0.4, 0.5), Format::Toml).unwrap();
    let (rate, k1_max, k2_max) = (20.0, 200.0, 100.0);
    let t = std::time::Instant::now();
    let d = scenario.design(&DesignOptions::new(rate, k1_max, k2_max)).unwrap().unwrap();
    eprintln!("designed {:?} {:?}, rate {} in {:?}", d.gains.k1_rows(), d.gains.k2_rows(), d.rate, t.elapsed());
    let (k1, k2) = (d.gains.k1_rows(), d.gains.k2_rows());
    assert!(k1.iter().chain(&k2).all(|r| r[0] == r[1]), "theta = q per segment");
    assert!(d.gains.as_uniform().is_none(), "the segments differ, so do their gains");
    assert_eq!(d.k1, k1[0][0].max(k1[1][0]));
    // The gains certify the rate, re-checked from the scenario written with them.
    let again = scenario.with_gain_rows(&d.gains).robust_certificate_at_least(rate).unwrap();
    assert!(again.certified && again.rate >= rate, "{again:?}");
    // Independent necessary condition: every corner's own decay reaches the rate.
    for (i, &length) in [0.4, 0.5].iter().enumerate() {
        let nominal = SegmentParams { length, ..Default::default() };
        let lowest = readme_grid_min(nominal, k1[i][0], k2[i][0], 2);
        assert!(lowest >= rate * (1.0 - 1e-9), "segment {i}: corner rate {lowest}");
    }
    // Every segment's k1 capped at 0.97 of the largest: no k2 pair on a scan grid certifies.
    let cap = 0.97 * d.k1;
    let capped: Vec<[f64; 2]> = k1.iter().map(|r| [r[0].min(cap); 2]).collect();
    let steps = 20;
    for a in 0..=steps {
        for b in 0..=steps {
            let k2 = [k2_max * a as f64 / steps as f64, k2_max * b as f64 / steps as f64];
            let gains = Gains::per_component(&capped, &[[k2[0]; 2], [k2[1]; 2]]).unwrap();
            let c = scenario.with_gain_rows(&gains).robust_certificate_at_least(rate).unwrap();
            assert!(!(c.certified && c.rate >= rate), "k1 {capped:?}, k2 {k2:?} certifies {}", c.rate);
        }
    }
}

#[test]
fn a_uniform_arm_gets_the_scalar_answer_and_per_component_matches_the_per_segment_one() {
    let uniform = Scenario::parse(&two_lengths(0.5, 0.5), Format::Toml).unwrap();
    let options = DesignOptions::new(20.0, 200.0, 100.0);
    let d = uniform.design(&options).unwrap().unwrap();
    assert_eq!(d.gains.as_uniform(), Some((d.k1, d.k2)));
    // The scalar search's answer: what the README reports for this box.
    assert!((d.k1 - 61.4240).abs() < 5e-5 && (d.k2 - 6.7776).abs() < 5e-5 && (d.rate - 20.0112).abs() < 5e-5, "{d:?}");
    // Per component on the uniform arm: theta = q rows, k1 within the search's 2 % of the
    // scalar answer (the same question, searched per class).
    let p = uniform.design(&options.per_component(true)).unwrap().unwrap();
    assert!(p.gains.k1_rows().iter().all(|r| r[0] == r[1]) && p.gains.k2_rows().iter().all(|r| r[0] == r[1]));
    assert!((p.k1 / d.k1 - 1.0).abs() < 0.02 && p.rate >= 20.0, "{p:?} vs {d:?}");
    // On the non-uniform arm the per-component search is the per-segment one.
    let skewed = Scenario::parse(&two_lengths(0.4, 0.5), Format::Toml).unwrap();
    let s = skewed.design(&options).unwrap().unwrap();
    let c = skewed.design(&options.per_component(true)).unwrap().unwrap();
    assert_eq!(c.gains, s.gains);
}

#[test]
fn design_out_writes_rows_for_a_non_uniform_arm_and_certify_and_simulate_read_them() {
    let path = scratch("design2-skewed.toml", &two_lengths(0.4, 0.5));
    let out = path.with_file_name("design2-g.toml");
    let o =
        flexarm(&["design", path.to_str().unwrap(), "--rate", "20", "--json", "--out", out.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(keys, ["certificate", "k1", "k2", "rate"], "no tuning rules for per-segment gains");
    let rows = |k: &str| -> Vec<[f64; 2]> { serde_json::from_value(v[k].clone()).unwrap() };
    let (k1, k2) = (rows("k1"), rows("k2"));
    assert_eq!(k1.len(), 2);
    assert_ne!(k1[0], k1[1]);
    let written = std::fs::read_to_string(&out).unwrap();
    assert!(written.contains("k1 = [["), "{written}");
    let c = flexarm(&["certify", out.to_str().unwrap(), "--json"], None);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    let cv: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    let gains: Gains = serde_json::from_value(cv["gains"].clone()).unwrap();
    assert_eq!((gains.k1_rows(), gains.k2_rows()), (k1, k2));
    // `certify` searches to its tolerance, design until the rate it was asked for; with
    // `--rate`, certify asks as design does and confirms the rate itself.
    let robust = &cv["robust"];
    assert!(robust["certified"] == true && robust["rate"].as_f64().unwrap() >= (1.0 - ROBUST_TOLERANCE) * 20.0);
    let c = flexarm(&["certify", out.to_str().unwrap(), "--json", "--rate", "20"], None);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    let cv: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    assert!(cv["robust"]["certified"] == true && cv["robust"]["rate"].as_f64().unwrap() >= 20.0, "{}", cv["robust"]);
    let c = flexarm(&["certify", out.to_str().unwrap(), "--rate", "500"], None);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    let said = String::from_utf8_lossy(&c.stdout);
    assert!(said.contains("required rate 500: NOT certified"), "{said}");
    assert_bad_input(&flexarm(&["certify", out.to_str().unwrap(), "--rate", "0"], None), &["--rate", "got 0"]);
    let s = flexarm(&["simulate", out.to_str().unwrap(), "--quiet"], None);
    assert_eq!(s.status.code(), Some(0), "{}", stderr(&s));
    assert!(s.stdout.len() > 1000);
    let text = flexarm(&["design", path.to_str().unwrap(), "--rate", "20", "--per-component"], None);
    assert_eq!(text.status.code(), Some(0), "{}", stderr(&text));
    let said = String::from_utf8_lossy(&text.stdout);
    assert!(said.contains("these gains certify rate") && said.contains("  segment 2: k1 = ["), "{said}");
    // Beyond reach: exit 2 with the largest certifiable rate and its gains (at the limits
    // for both segments here, so one number each), that rate within the search's tolerance
    // of the lowest plant's own rate there.
    let o = flexarm(&["design", path.to_str().unwrap(), "--rate", "500", "--k1-max", "50", "--k2-max", "5"], None);
    assert_bad_input(&o, &["no gains with k1 <= 50 and k2 <= 5 certify rate 500", "(k1 = 50, k2 = 5.000000)"]);
    let err = stderr(&o);
    let best: f64 =
        err.split("the largest certifiable rate is ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    let lowest = [0.4, 0.5]
        .iter()
        .map(|&length| readme_grid_min(SegmentParams { length, ..Default::default() }, 50.0, 5.0, 5))
        .fold(f64::INFINITY, f64::min);
    assert!(best <= lowest * (1.0 + 1e-9) && best >= (1.0 - ROBUST_TOLERANCE) * lowest, "{best} vs {lowest}");
}
