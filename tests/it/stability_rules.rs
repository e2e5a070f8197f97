//! The tuning rules against independent references: for one exact plant without h, the
//! closed-form pole condition (both poles at real part ≤ −R/2); for random boxes, bounds and
//! rates, the robust certificate of gains the rules admit; on the README box, the gains
//! `design` finds.

use flexarm::stability::design::DesignOptions;
use std::sync::atomic::{AtomicUsize, Ordering};

use flexarm::model::{ParameterBox, params_from_array};
use flexarm::prelude::*;
use flexarm::scenario::{Scenario, UncertaintySpec};
use flexarm::stability::rules::{HOLDS_FOR, WorstCase};
use flexarm::stability::{LoopUncertainty, RobustCertifier};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

use crate::stability_loop::{cases, runner};

fn target(n: usize) -> Vec<Vector2<f64>> {
    vec![Vector2::new(-PI / 14.0, -PI / 24.0); n]
}

/// The real parts of the roots of `s² + a1 s + a0`.
fn pole_real_parts(a0: f64, a1: f64) -> [f64; 2] {
    let disc = a1 * a1 - 4.0 * a0;
    if disc >= 0.0 { [0.5 * (-a1 - disc.sqrt()), 0.5 * (-a1 + disc.sqrt())] } else { [-0.5 * a1; 2] }
}

#[test]
fn for_one_plant_without_h_the_rules_are_the_pole_condition_real_part_at_most_minus_r_over_2() {
    for (params, rate) in [
        (SegmentParams::default(), 20.0),
        (SegmentParams { inertia_density: 0.07, elastic: 0.96, stiffness: 1.6, ..Default::default() }, 12.0),
        // EI* < 0: open-loop unstable.
        (SegmentParams { length: 1.0, stiffness: 0.3, ..Default::default() }, 5.0),
    ] {
        let seg = Segment::new(params).unwrap();
        let (ip, b, cs, eis) = (params.inertia_density, params.damping, seg.input_gain(), seg.effective_stiffness());
        let exact = ParameterBox::default().segment_box(params);
        let w = WorstCase::new(&[exact], &UncertaintyBound::zero()).unwrap();
        // (R1): a1 = (b + c*k2)/I_p ≥ R.
        let k2_pole = (rate * ip - b) / cs;
        assert!((w.k2_required(rate, 0.0) - k2_pole.max(0.0)).abs() <= 1e-12 * k2_pole.abs().max(1.0));
        let base = k2_pole.max(0.0);
        for k2 in [base * 1.01 + 0.01, base * 1.5 + 0.5, base * 3.0 + 2.0] {
            // (R2) at ν = 0: a0 − a1R/2 + R²/4 = 0 solved for k1.
            let a1 = (b + cs * k2) / ip;
            let k1_pole = (ip * (a1 * rate / 2.0 - rate * rate / 4.0) - eis) / cs;
            let k1 = w.k1_required(rate, 0.0, k2);
            assert!((k1 - k1_pole.max(0.0)).abs() <= 1e-9 * k1_pole.abs().max(1.0), "{k1} vs {k1_pole}");
            // Just above it both poles lie left of −R/2; just below, one does not.
            for (factor, inside) in [(1.0 + 1e-6, true), (1.0 - 1e-3, false)] {
                let k1 = k1_pole * factor;
                if k1 <= 0.0 {
                    continue;
                }
                let a0 = (eis + cs * k1) / ip;
                let slowest = pole_real_parts(a0, a1)[1];
                assert_eq!(slowest <= -0.5 * rate, inside, "k1 {k1} k2 {k2}: pole {slowest}");
                assert_eq!(w.holds(rate, 0.0, k1, k2), inside);
            }
        }
    }
}

#[test]
fn gains_satisfying_the_tuning_rules_always_certify_the_rate_robustly() {
    let admitted = AtomicUsize::new(0);
    let strategy = (
        (0.03f64..0.08, 0.2f64..0.8, 0.5f64..1.0, 1.5f64..3.0, 0.4f64..0.6),
        1usize..=2,
        prop::collection::vec(prop::option::of((0.0f64..0.3, 0.0f64..0.3)), 5),
        (0.5f64..25.0, 0.0f64..1.0, 0.1f64..0.9),
        (prop::option::of((-0.5f64..0.5, -0.2f64..0.2)), any::<bool>()),
    );
    runner(61)
        .run(&strategy, |((ip, b, c, ei, l), n, widths, (rate, u, v), (sine, stacked))| {
            let nominal = [ip, b, c, ei, l];
            let iv: Vec<Option<[f64; 2]>> =
                (0..5).map(|k| widths[k].map(|(lo, hi)| [nominal[k] * (1.0 - lo), nominal[k] * (1.0 + hi)])).collect();
            let plants = ParameterBox::new(iv[0], iv[1], iv[2], iv[3], iv[4]).unwrap();
            let arm = Arm::uniform(n, Segment::new(params_from_array(nominal)).unwrap()).unwrap();
            let t = target(n);
            let h: Box<dyn HModel> = match sine {
                Some((a, mu)) => Box::new(SineViscous::new(a, mu).unwrap()),
                None => Box::new(NoH),
            };
            // The stacked reading of the model's class (over the box's lengths, which the
            // stated bound must cover), or the class itself.
            let own = match iv[4] {
                Some(lengths) => {
                    h.over_lengths(&arm, lengths, &t.iter().flat_map(|v| [v.x, v.y]).collect::<Vec<_>>()).unwrap().0
                }
                None => h.bound(&arm),
            };
            let u_spec = if stacked {
                LoopUncertainty::new(Some(own.stacked()), 0.0, 1.0).unwrap()
            } else {
                LoopUncertainty::model()
            };
            let certifier = |k1: f64, k2: f64| {
                let law = PdFeedforward::new(&arm, k1, k2, &t, &*h).unwrap();
                let rules = RobustCertifier::new(&arm, &*h, &law, u_spec, plants).unwrap().tuning_rules(rate, 200.0);
                (law, rules)
            };
            let rules = certifier(1.0, 1.0).1.unwrap();
            let Some(k1_min) = rules.k1_min else { return Ok(()) };
            let k1 = k1_min * (1.0 + 0.05 + u) + 0.05;
            let at_k1 = certifier(k1, 1.0).1.unwrap();
            let (Some(lo), Some(hi)) = (at_k1.k2_min, at_k1.k2_max) else {
                return Err(TestCaseError::fail(format!("no k2 window above k1_min: {at_k1:?}")));
            };
            let k2 = lo + v * (hi - lo);
            let (law, checked) = certifier(k1, k2);
            let checked = checked.unwrap();
            prop_assert!(checked.satisfied, "{checked:?}");
            prop_assert_eq!(checked.holds_for.as_str(), HOLDS_FOR);
            admitted.fetch_add(1, Ordering::Relaxed);
            // The independent check: the robust certificate, refined until it reaches R.
            let cert = RobustCertifier::new(&arm, &*h, &law, u_spec, plants)
                .unwrap()
                .required_rate(rate)
                .tolerance(1e-6)
                .unwrap()
                .max_cells(4096)
                .certify()
                .unwrap();
            prop_assert!(
                cert.certified && cert.rate >= rate,
                "rules admit k1 {k1}, k2 {k2} for rate {rate} on {plants:?} ({checked:?}) but: {:?} rate {}",
                cert.reason,
                cert.rate
            );
            Ok(())
        })
        .unwrap();
    eprintln!("tuning rules: {} of {} cases admitted gains", admitted.load(Ordering::Relaxed), cases());
    assert!(admitted.load(Ordering::Relaxed) > cases() as usize / 2);
}

#[test]
fn on_the_readme_box_the_rules_admit_a_k1_within_5_percent_of_the_designed_one() {
    let mut s = Scenario::built_in("fig5").unwrap();
    s.uncertainty = Some(UncertaintySpec {
        inertia: Some([0.04, 0.07]),
        elastic: Some([0.64, 0.96]),
        stiffness: Some([1.6, 2.4]),
        ..Default::default()
    });
    let d = s.design(&DesignOptions::new(20.0, 200.0, 100.0)).unwrap().unwrap();
    let rules = d.rules.clone().expect("design reports the rules");
    let k1_min = rules.k1_min.expect("the rules admit gains");
    assert!(k1_min <= d.k1 && d.k1 <= 1.05 * k1_min, "rules k1 > {k1_min}, designed {}", d.k1);
    // h = 0 here: with ν = 0 the worst cases are (R1) k2 ≥ (R I_hi − b)/c*_lo and (R2).
    let c_lo = 0.5 * 0.64 / 2.4;
    assert!((rules.k2_min.unwrap() - (20.0 * 0.07 - 0.5) / c_lo).abs() < 1e-9, "{rules:?}");
    assert!(rules.satisfied && rules.k2_min.unwrap() <= d.k2 && d.k2 <= rules.k2_max.unwrap(), "{rules:?} {d:?}");
}
