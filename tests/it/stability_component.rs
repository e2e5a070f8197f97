//! The per-component classes: what the h-models report, the stacked classes they imply,
//! and the tight check's exact per-component worst case, against a brute-force scan of
//! directions and simulations under the worst admissible per-component h.

use flexarm::model::{RandomAdmissible, UncertaintyClass};
use flexarm::prelude::*;
use flexarm::stability::{Adversary, Certificate};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tight(arm: &Arm, k1: f64, k2: f64, bound: UncertaintyBound) -> Certificate {
    Certifier::with_bound(arm, k1, k2, bound).unwrap().tight().unwrap()
}

#[test]
fn component_classes_imply_the_stacked_ones_and_add_per_component() {
    let arm = Arm::paper(2).unwrap();
    let b = UncertaintyBound::component_sum(0.15, 0.1).unwrap();
    assert!((b.eta1() - 0.3 * 0.5).abs() < 1e-15 && (b.eta2() - 0.1).abs() < 1e-15);
    // Gravity couples segments: stacked.
    assert_eq!(Gravity::new(1.0).unwrap().bound(&arm).class(), UncertaintyClass::Sum);
    // Per-component classes imply the stacked ones with the same constants.
    let s = UncertaintyBound::component_sum(0.2, 0.3).unwrap().stacked();
    assert_eq!((s.class(), s.eta1(), s.eta2()), (UncertaintyClass::Sum, 0.2, 0.3));
    let s = UncertaintyBound::component_both(1.0, 0.3).unwrap().stacked();
    assert_eq!((s.class(), s.eta1(), s.eta2()), (UncertaintyClass::Both, 1.0, 0.3));
    // Sums of per-component models stay per-component; with gravity they become stacked.
    let two = b.plus(&UncertaintyBound::component_both(1.0, 0.4).unwrap());
    assert_eq!(two.class(), UncertaintyClass::ComponentSum);
    assert!((two.eta1() - 0.65).abs() < 1e-15 && (two.eta2() - 0.3).abs() < 1e-15);
    let mixed = b.plus(&Gravity::new(1.0).unwrap().bound(&arm));
    assert_eq!(mixed.class(), UncertaintyClass::Sum);
}

#[test]
fn sine_viscous_obeys_its_component_sum_bound_per_component() {
    let arm = Arm::paper(3).unwrap();
    let model = SineViscous::new(-0.7, 0.4).unwrap();
    let b = UncertaintyBound::component_sum(0.7 * 0.5, 0.4).unwrap();
    // The model reports exactly this, the tightest class it satisfies.
    assert_eq!(model.bound(&arm), b);
    let target = [0.3, -0.2, 0.1, 0.0, -0.4, 0.2];
    let h_d = model.eval(&arm, &target, &[0.0; 6]);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..2000 {
        let kappa: Vec<f64> = (0..6).map(|k| target[k] + rng.random_range(-3.0..3.0)).collect();
        let dkappa: Vec<f64> = (0..6).map(|_| rng.random_range(-5.0..5.0)).collect();
        let h = model.eval(&arm, &kappa, &dkappa);
        for k in 0..6 {
            let limit = b.component_max_magnitude(kappa[k] - target[k], dkappa[k]);
            assert!((h[k] - h_d[k]).abs() <= limit * (1.0 + 1e-12) + 1e-15, "k = {k}");
        }
    }
}

/// `max over directions` of the per-component worst `(V̇ + rate V)/V` for segment 0 of the
/// certificate, by brute force over `n` angles: `xᵀ(PA + AᵀP)x + 2|BᵀPx|·m(x) + rate·xᵀPx`.
fn brute_force_margin(arm: &Arm, k1: f64, k2: f64, c: &Certificate, rate: f64, n: usize) -> f64 {
    let s = arm.segments()[0];
    let ip = s.inertia_density();
    let a0 = (s.effective_stiffness() + s.input_gain() * k1) / ip;
    let a1 = (s.damping() + s.input_gain() * k2) / ip;
    let b2 = 2.0 / (s.length() * ip);
    let p = c.lyapunov[0];
    let mut worst = f64::NEG_INFINITY;
    for j in 0..n {
        let phi = PI * j as f64 / n as f64;
        let (e, de) = (phi.cos(), phi.sin());
        let v = p[0][0] * e * e + 2.0 * p[0][1] * e * de + p[1][1] * de * de;
        // ẋ = (ė, −a0 e − a1 ė + b2 w).
        let vdot0 = 2.0 * ((p[0][0] * e + p[0][1] * de) * de + (p[0][1] * e + p[1][1] * de) * (-a0 * e - a1 * de));
        let bpx = b2 * (p[0][1] * e + p[1][1] * de);
        let m = c.bound.component_max_magnitude(e, de);
        worst = worst.max((vdot0 + 2.0 * bpx.abs() * m + rate * v) / v);
    }
    worst
}

#[test]
fn per_component_rate_holds_for_every_direction_and_is_tight_for_its_p() {
    let arm = Arm::paper(2).unwrap();
    for bound in [
        UncertaintyBound::component_sum(0.15, 0.1).unwrap(),
        UncertaintyBound::component_both(1.0, 0.3).unwrap(),
        UncertaintyBound::component_sum(0.66, 0.44).unwrap(),
    ] {
        let c = tight(&arm, 20.0, 8.0, bound);
        assert!(c.is_guarantee(), "{bound:?}: {:?}", c.failure);
        let at = brute_force_margin(&arm, 20.0, 8.0, &c, c.rate, 200_000);
        assert!(at <= 1e-9, "{bound:?}: worst (V' + rate V)/V = {at}");
        // A rate 0.1 % larger fails for this P in some direction: the check is exact.
        let above = brute_force_margin(&arm, 20.0, 8.0, &c, 1.001 * c.rate, 200_000);
        assert!(above > 0.0, "{bound:?}: 1.001·rate still holds ({above})");
    }
}

/// The stacked class with the same constants (the sound fallback), for comparison.
fn stacked_rate(arm: &Arm, bound: UncertaintyBound) -> f64 {
    let t = tight(arm, 20.0, 8.0, bound.stacked());
    if t.certified { t.rate } else { 0.0 }
}

#[test]
fn per_component_rates_are_at_least_the_stacked_ones_and_their_ratios() {
    let arm = Arm::paper(2).unwrap();
    // Near the stacked class's margin: 0.97 of the largest scale the stacked Sum survives.
    let base = UncertaintyBound::sum(0.15, 0.1).unwrap();
    let margin = Certifier::with_bound(&arm, 20.0, 8.0, base).unwrap().max_uncertainty_scale().unwrap();
    let near = UncertaintyBound::component_sum(0.97 * margin * 0.15, 0.97 * margin * 0.1).unwrap();
    for bound in
        [UncertaintyBound::component_sum(0.15, 0.1).unwrap(), UncertaintyBound::component_both(1.0, 0.3).unwrap(), near]
    {
        let stacked = stacked_rate(&arm, bound);
        let exact = tight(&arm, 20.0, 8.0, bound);
        assert!(exact.is_guarantee());
        eprintln!(
            "{:?}({:.4}, {:.4}): per-component rate {:.4}, stacked {:.4}, ratio {:.3}",
            bound.class(),
            bound.eta1(),
            bound.eta2(),
            exact.rate,
            stacked,
            exact.rate / stacked
        );
        assert!(exact.rate >= stacked * (1.0 - 1e-9), "{bound:?}: {} < stacked {stacked}", exact.rate);
        // Away from the margin the stacked rate is already the worst vertex's: no gain.
        // Near it the per-component worst case is much faster (2.6 at 0.97 of the margin).
        let ratio = exact.rate / stacked;
        if bound == near {
            assert!(ratio > 2.0, "near the stacked margin: ratio {ratio}");
        } else {
            assert!(ratio < 1.01, "{bound:?}: ratio {ratio}");
        }
    }
}

fn run_envelope(arm: &Arm, h: &dyn HModel, c: &Certificate, k: (f64, f64), start: ArmState) -> f64 {
    let target = vec![Vector2::new(-0.2, 0.1); arm.n_segments()];
    let mut law = PdFeedforward::linear(arm, k.0, k.1, &target).unwrap();
    let run =
        Simulation::new(arm, h, &mut law).time_span(0.0, 1.5).initial_state(start).run().unwrap().completed().unwrap();
    c.envelope(&run, &target).unwrap().worst_ratio
}

#[test]
fn component_certificates_hold_under_the_worst_per_component_h_and_random_admissible_h() {
    let mut runner = TestRunner::new_with_rng(
        Config { cases: 24, failure_persistence: None, ..Config::default() },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[11; 32]),
    );
    let strategy = (
        1usize..=3,
        5.0f64..40.0,
        2.0f64..12.0,
        0.0f64..3.0,
        0.0f64..0.6,
        any::<bool>(),
        -1.0f64..1.0,
        -3.0f64..3.0,
        0u64..1000,
    );
    runner
        .run(&strategy, |(n, k1, k2, eta1, eta2, sum, e0, de0, seed)| {
            let arm = Arm::paper(n).unwrap();
            let bound = if sum {
                UncertaintyBound::component_sum(eta1, eta2).unwrap()
            } else {
                UncertaintyBound::component_both(eta1, eta2).unwrap()
            };
            let c = tight(&arm, k1, k2, bound);
            if !c.certified {
                return Ok(());
            }
            let target = vec![Vector2::new(-0.2, 0.1); n];
            let start = ArmState::new(
                &vec![Vector2::new(-0.2 + e0, 0.1 - 0.5 * e0); n],
                &vec![Vector2::new(de0, -0.3 * de0); n],
            )
            .unwrap();
            let adversary = Adversary::new(&c, &arm, &target).unwrap();
            let w = run_envelope(&arm, &adversary, &c, (k1, k2), start.clone());
            prop_assert!(w <= 1.0 + 1e-6, "adversary: {w}");
            let random = RandomAdmissible::new(bound, &target, seed).unwrap();
            let w = run_envelope(&arm, &random, &c, (k1, k2), start);
            prop_assert!(w <= 1.0 + 1e-6, "random: {w}");
            Ok(())
        })
        .unwrap();
}

#[test]
fn scenario_files_accept_the_per_component_classes() {
    use flexarm::scenario::{Format, Scenario};
    for (name, class) in
        [("component-both", UncertaintyClass::ComponentBoth), ("component-sum", UncertaintyClass::ComponentSum)]
    {
        let text = format!(
            "segments = 2\nt_end = 1.0\n[target]\nkappa = [[-0.2, 0.1], [-0.2, 0.1]]\n[controller]\nlaw = \"pd-feedforward\"\n\
             k1 = 20.0\nk2 = 8.0\n[uncertainty]\nclass = \"{name}\"\neta1 = 0.15\neta2 = 0.1\n"
        );
        let s = Scenario::parse(&text, Format::Toml).unwrap_or_else(|e| panic!("{e}"));
        let b = s.prepare().unwrap().uncertainty;
        assert_eq!((b.class(), b.eta1(), b.eta2()), (class, 0.15, 0.1));
        // And back out under the same name.
        assert!(s.to_toml().contains(&format!("class = \"{name}\"")), "{}", s.to_toml());
    }
}
