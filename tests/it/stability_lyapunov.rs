//! V along trajectories (eq. 19), the adversarial h, the result type's serde form, the bound
//! taken from the h-model, and the gain map.

use flexarm::prelude::*;
use flexarm::stability::{Adversary, GainMap, Method};

fn sanity() -> (Arm, Certifier) {
    let arm = Arm::paper(2).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(1.0, 0.3).unwrap()).unwrap();
    (arm, c)
}

/// For the paper's certificates `V` is eq. (19) summed over components.
#[test]
fn lyapunov_value_of_paper_certificate_is_equation_19() {
    let (_, c) = sanity();
    let p = PaperParameters::new(5.0, 3.0, 1.0).unwrap();
    let cert = c.corrected_at(p);
    let target = [0.1, -0.2, 0.3, 0.0];
    let state = [0.2, -0.1, 0.25, 0.05, 1.0, -0.5, 0.3, 0.2];
    let ip = 0.05;
    let mut v19 = 0.0;
    for k in 0..4 {
        let (e, de) = (state[k] - target[k], state[4 + k]);
        v19 += 0.5 * (5.0 * e * e + 3.0 * ip * de * de + 2.0 * 1.0 * ip * e * de);
    }
    let v = cert.lyapunov_value(&state, &target).unwrap();
    assert!((v - v19).abs() < 1e-15, "{v} vs {v19}");
    assert!(matches!(cert.lyapunov_value(&state[..4], &target), Err(Error::DimensionMismatch { .. })));
    assert!(matches!(cert.lyapunov_value(&state, &target[..2]), Err(Error::DimensionMismatch { .. })));
}

/// The adversary is admissible with equality (‖Δh‖ = the class's largest magnitude), points
/// along (BᵀP x_k)_k, vanishes at the target, and maximises V̇ among random admissible
/// directions.
#[test]
fn adversary_is_admissible_with_equality_and_maximises_vdot() {
    let (arm, c) = sanity();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    for cert in [c.tight().unwrap(), c.rebound(UncertaintyBound::sum(1.0, 0.3).unwrap()).tight().unwrap()] {
        let adv = Adversary::new(&cert, &arm, &target).unwrap();
        assert_eq!(adv.bound(&arm), cert.bound);
        let kd = [target[0].x, target[0].y, target[1].x, target[1].y];
        assert!(adv.eval(&arm, &kd, &[0.0; 4]).iter().all(|v| *v == 0.0));
        let kappa = [kd[0] + 0.1, kd[1] - 0.05, kd[2] + 0.02, kd[3]];
        let dkappa = [0.3, -0.2, 0.0, 0.4];
        let h = adv.eval(&arm, &kappa, &dkappa);
        let e: Vec<f64> = (0..4).map(|k| kappa[k] - kd[k]).collect();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let m = cert.bound.max_magnitude(norm(&e), norm(&dkappa));
        assert!((norm(&h) - m).abs() < 1e-12 * m, "{} vs {m}", norm(&h));
        // V̇'s w-part is Σ 2 x_kᵀ P B w_k; the adversary beats random admissible directions.
        let b2 = 2.0 / (0.5 * 0.05);
        let gain = |w: &[f64]| -> f64 {
            (0..4)
                .map(|k| {
                    let p = &cert.lyapunov[k / 2];
                    2.0 * (p[0][1] * e[k] + p[1][1] * dkappa[k]) * b2 * w[k]
                })
                .sum()
        };
        let best = gain(&h);
        for seed in 0..50u64 {
            let r = RandomAdmissible::new(cert.bound, &target, seed).unwrap().eval(&arm, &kappa, &dkappa);
            assert!(gain(&r) <= best + 1e-12, "seed {seed}");
        }
    }
    // No P, no adversary.
    let empty = c.rebound(UncertaintyBound::both(100.0, 100.0).unwrap()).tight().unwrap();
    assert!(matches!(Adversary::new(&empty, &arm, &target), Err(Error::Unsupported(_))));
    assert!(matches!(Adversary::new(&c.tight().unwrap(), &arm, &target[..1]), Err(Error::DimensionMismatch { .. })));
}

#[test]
fn certificate_round_trips_through_json() {
    let (_, c) = sanity();
    for cert in c.all().unwrap() {
        let json = serde_json::to_string(&cert).unwrap();
        let back: Certificate = serde_json::from_str(&json).unwrap();
        assert_eq!(back, cert);
    }
    let t = c.rebound(UncertaintyBound::both(50.0, 50.0).unwrap()).tight().unwrap();
    let json = serde_json::to_string(&t).unwrap();
    assert!(json.contains("uncertainty-too-large"), "{json}");
}

/// Unless overridden, the checks use the bound the h-model reports (here gravity plus
/// friction: class Sum).
#[test]
fn certifier_takes_the_bound_from_the_h_model() {
    let arm = Arm::paper(3).unwrap();
    let h = HSum(Gravity::new(0.2).unwrap(), SineViscous::new(0.3, 0.05).unwrap());
    let c = Certifier::new(&arm, 20.0, 8.0, &h).unwrap();
    assert_eq!(c.bound(), h.bound(&arm));
    assert_eq!(c.bound().class(), UncertaintyClass::Sum);
    let t = c.tight().unwrap();
    assert!(t.is_guarantee());
    assert_eq!(t.bound, h.bound(&arm));
    let pd = PdFeedforward::new(&arm, 20.0, 8.0, &[Vector2::new(0.1, 0.0); 3], &h).unwrap();
    let from_pd = Certifier::for_controller(&arm, &pd, &h).unwrap();
    assert_eq!(from_pd, c);
    assert!(matches!(
        Certifier::for_controller(&Arm::paper(2).unwrap(), &pd, &h),
        Err(Error::DimensionMismatch { .. })
    ));
}

/// The envelope check flags a trajectory that violates it: the printed counterexample's
/// "certificate" claims nothing (rate 0), so a diverging run has ratio ≫ 1.
#[test]
fn envelope_check_detects_violation_and_validates_input() {
    let arm = Arm::paper(1).unwrap();
    let bound = UncertaintyBound::both(5.0, 5.0).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap();
    let printed = c.printed_at(PaperParameters::new(5.0, 3.0, 1.0).unwrap());
    let target = [Vector2::new(0.1, 0.0)];
    let adv = Adversary::new(&printed, &arm, &target).unwrap();
    let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let init = ArmState::from_kappa(&[Vector2::new(0.2, 0.0)]).unwrap();
    let traj = Simulation::new(&arm, &adv, &mut pd)
        .time_span(0.0, 2.0)
        .initial_state(init)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let env = printed.envelope(&traj, &target).unwrap();
    assert!(!env.holds(1e-6) && env.worst_ratio > 100.0, "{}", env.worst_ratio);
    assert_eq!(env.values.len(), traj.len());
    assert!(matches!(printed.envelope(&traj, &[target[0]; 2]), Err(Error::DimensionMismatch { .. })));
}

#[test]
fn gain_map_marks_where_each_check_certifies() {
    let arm = Arm::paper(1).unwrap();
    let bound = UncertaintyBound::both(1.0, 0.3).unwrap();
    let map = GainMap::compute(&arm, bound, &[0.0, 20.0], &[0.0, 8.0]).unwrap();
    assert_eq!(map.points.len(), 4);
    let p = map.point(1, 1).unwrap();
    assert_eq!((p.k1, p.k2), (20.0, 8.0));
    assert!(p.printed);
    assert!((p.tight_rate.unwrap() - 4.909).abs() < 0.01);
    assert!((p.corrected_rate.unwrap() - 0.2141).abs() < 1e-3);
    assert_eq!(p.best_method, Some(Method::Tight));
    // K2 = 0: b = 0.5 < 2η2/l = 1.2, the corrected check cannot certify.
    assert!(map.point(1, 0).unwrap().corrected_rate.is_none());
    assert!(map.point(2, 0).is_none());
    let csv = map.to_csv();
    assert_eq!(csv.lines().count(), 5);
    let back: GainMap = serde_json::from_str(&serde_json::to_string(&map).unwrap()).unwrap();
    assert_eq!(back, map);
    assert!(matches!(GainMap::compute(&arm, bound, &[], &[1.0]), Err(Error::InvalidParameter { .. })));
    assert!(matches!(GainMap::compute(&arm, bound, &[-1.0], &[1.0]), Err(Error::InvalidParameter { .. })));
}
