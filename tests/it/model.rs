//! The plant (eqs. 2, 4, 5) and the h-models' reported bounds (eqs. 8–9, theory.md §2).

use flexarm::prelude::*;
use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

#[test]
fn default_segment_has_the_documented_derived_coefficients() {
    let s = Segment::default();
    // EI* = EI/l − (l/2)c = 2/0.5 − 0.25·0.8 = 3.8; c* = lc/EI = 0.5·0.8/2 = 0.2.
    assert!((s.effective_stiffness() - 3.8).abs() < 1e-15);
    assert!((s.input_gain() - 0.2).abs() < 1e-15);
    assert!(!s.is_open_loop_unstable());
}

#[test]
fn gravity_prefix_sum_norm_matches_the_singular_value_of_the_ones_matrix() {
    for n in 1..=25 {
        let l = DMatrix::<f64>::from_fn(n, n, |i, j| if j <= i { 1.0 } else { 0.0 });
        let sigma: f64 = l.singular_values().max();
        let closed = Gravity::prefix_sum_norm(n);
        assert!((sigma - closed).abs() < 1e-10 * sigma, "n = {n}: {sigma} vs {closed}");
    }
}

#[test]
fn gravity_on_segment_i_uses_the_inclination_of_segments_one_to_i() {
    let arm = Arm::paper(4).unwrap();
    let g = Gravity::new(1.7).unwrap();
    let kappa = [0.3, -0.1, -0.2, 0.4, 0.5, 0.0, 0.1, 0.2];
    let h = g.eval(&arm, &kappa, &[0.0; 8]);
    for i in 0..4 {
        // Direct O(N²) sum, independent of the model's prefix sum.
        let theta: f64 = (0..=i).map(|j| 0.5 * kappa[2 * j]).sum();
        assert!((h[2 * i] - 1.7 * theta.sin()).abs() < 1e-15);
        assert_eq!(h[2 * i + 1], 0.0);
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// `‖h(κ, κ̇) − h(κ_d, 0)‖` against the model's own reported bound at random points.
fn check_bound(model: &dyn HModel, arm: &Arm, target: &[f64], kappa: &[f64], dkappa: &[f64]) -> Result<(), String> {
    let zeros = vec![0.0; target.len()];
    let dh: Vec<f64> =
        model.eval(arm, kappa, dkappa).iter().zip(model.eval(arm, target, &zeros)).map(|(a, b)| a - b).collect();
    let e: Vec<f64> = kappa.iter().zip(target).map(|(k, t)| k - t).collect();
    let bound = model.bound(arm).max_magnitude(norm(&e), norm(dkappa));
    if norm(&dh) <= bound * (1.0 + 1e-12) + 1e-14 {
        Ok(())
    } else {
        Err(format!("‖Δh‖ = {} > {bound}", norm(&dh)))
    }
}

#[test]
fn built_in_h_models_satisfy_their_reported_bounds() {
    let mut runner = TestRunner::new_with_rng(
        Config { cases: 2000, failure_persistence: None, ..Config::default() },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    );
    let strategy = (1usize..6, any::<u64>(), prop::collection::vec(-3.0f64..3.0, 60), -2.0f64..2.0, -1.0f64..1.0);
    runner
        .run(&strategy, |(n, seed, xs, a, mu)| {
            let arm = Arm::paper(n).unwrap();
            let m = 2 * n;
            let (target, kappa, dkappa) = (&xs[..m], &xs[m..2 * m], &xs[2 * m..3 * m]);
            let per_segment: Vec<Vector2<f64>> = target.chunks(2).map(|c| Vector2::new(c[0], c[1])).collect();
            let sv = SineViscous::new(a, mu).unwrap();
            let grav = Gravity::new(a).unwrap();
            let both =
                RandomAdmissible::new(UncertaintyBound::both(1.0 + a.abs(), 0.5).unwrap(), &per_segment, seed).unwrap();
            let sum =
                RandomAdmissible::new(UncertaintyBound::sum(0.7, 1.0 + mu.abs()).unwrap(), &per_segment, seed).unwrap();
            let models: [&dyn HModel; 6] = [&sv, &grav, &HSum(sv, grav), &both, &sum, &HSum(both.clone(), sv)];
            for model in models {
                check_bound(model, &arm, target, kappa, dkappa).map_err(TestCaseError::fail)?;
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn random_admissible_h_attains_a_large_part_of_its_budget() {
    // A test model that never pushes would make "any admissible h" tests vacuous.
    let arm = Arm::paper(3).unwrap();
    let target = [Vector2::new(0.1, -0.2); 3];
    let model = RandomAdmissible::new(UncertaintyBound::both(2.0, 2.0).unwrap(), &target, 3).unwrap();
    let kappa = [0.5, 0.1, -0.3, 0.2, 0.0, 0.4];
    let dkappa = [0.3, -0.2, 0.1, 0.5, -0.4, 0.2];
    let dh = model.eval(&arm, &kappa, &dkappa);
    let e: Vec<f64> = kappa.iter().zip([0.1, -0.2, 0.1, -0.2, 0.1, -0.2]).map(|(k, t)| k - t).collect();
    let budget = UncertaintyBound::both(2.0, 2.0).unwrap().max_magnitude(norm(&e), norm(&dkappa));
    assert!(norm(&dh) >= 0.5 * budget, "‖Δh‖ = {} of budget {budget}", norm(&dh));
}

#[test]
fn bounds_add_within_a_class_and_convert_across_classes() {
    let a = UncertaintyBound::sum(1.0, 0.5).unwrap();
    let b = UncertaintyBound::sum(0.25, 2.0).unwrap();
    let s = a.plus(&b);
    assert_eq!((s.class(), s.eta1(), s.eta2()), (UncertaintyClass::Sum, 1.25, 2.5));
    let both = UncertaintyBound::both(2.0, 4.0).unwrap();
    let mixed = both.plus(&a);
    // min(x, y) ≤ (x + y)/2: Both(2, 4) ⊂ Sum(1, 2).
    assert_eq!((mixed.class(), mixed.eta1(), mixed.eta2()), (UncertaintyClass::Sum, 2.0, 2.5));
    assert_eq!(UncertaintyBound::zero().plus(&both), both);
}

#[test]
fn segment_and_arm_round_trip_through_json_and_reject_invalid_values() {
    let arm =
        Arm::new(vec![Segment::default(), Segment::new(SegmentParams { length: 0.3, ..Default::default() }).unwrap()])
            .unwrap();
    let json = serde_json::to_string(&arm).unwrap();
    let back: Arm = serde_json::from_str(&json).unwrap();
    assert_eq!(back, arm);
    assert!(!arm.is_uniform());
    let bad = json.replace("\"length\":0.3", "\"length\":-0.3");
    let err = serde_json::from_str::<Arm>(&bad).unwrap_err().to_string();
    assert!(err.contains("length") && err.contains("-0.3"), "{err}");
    assert!(serde_json::from_str::<Arm>("[]").unwrap_err().to_string().contains("at least one segment"));
    let unknown = json.replacen("\"damping\"", "\"dampening\"", 1);
    assert!(serde_json::from_str::<Arm>(&unknown).is_err());
}
