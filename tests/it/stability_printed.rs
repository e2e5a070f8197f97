//! Theorem 1's conditions as printed: evaluated exactly, searched by LP — and shown not to
//! imply stability (theory.md §4).

use flexarm::integrate::ExplicitRk;
use flexarm::prelude::*;
use flexarm::stability::lp::max_min_slack;
use flexarm::stability::{Adversary, Failure};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn slack(c: &Certificate, name: &str) -> f64 {
    c.slacks.iter().find(|s| s.name.starts_with(name)).unwrap_or_else(|| panic!("no slack {name}")).value
}

/// Hand-evaluated (16)–(18), (29)–(30) for the counterexample of theory.md §4.4:
/// EI* = 3.8, c* = 0.2, K1 = 20, K2 = 8, α = 5, β = 3, γ = 1, η = 5, l = 0.5, b = 0.5, I_p = 0.05.
#[test]
fn printed_slacks_match_hand_evaluation_of_16_to_18_and_29_30() {
    let arm = Arm::paper(1).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(5.0, 5.0).unwrap()).unwrap();
    let p = c.printed_at(PaperParameters::new(5.0, 3.0, 1.0).unwrap());
    // cross = α − bγ − βEI* = 5 − 0.5 − 11.4 = −6.9
    // (16): lhs = 4 + 0.25·0.2·(60 + 8) = 7.4; rhs = 3.8 − 20 + 1.725 = −14.475
    assert!((slack(&p, "(16)") - 21.875).abs() < 1e-12);
    // (17): lhs = 4.8 + 0.2·68 = 18.4; rhs = 11.4 − 60 + 6.9 = −41.7
    assert!((slack(&p, "(17)") - 60.1).abs() < 1e-12);
    assert!((slack(&p, "(18a)") - 4.975).abs() < 1e-12);
    assert!((slack(&p, "(18b)") - 1.0).abs() < 1e-12);
    // (29): 7.4 + 3.8 − 20 + 1.725 = −7.075; (30): 18.4 + 11.4 − 60 + 6.9 = −23.3
    assert!((slack(&p, "delta1 (29)") + 7.075).abs() < 1e-12);
    assert!((slack(&p, "delta2 (30)") + 23.3).abs() < 1e-12);
    assert!(p.certified && !p.sound && !p.is_guarantee());
    // (16)–(17) hold although (29)–(30) are negative, so (34) claims nothing here.
    assert_eq!(p.rate, 0.0);
}

/// theory.md §4.4: (16)–(18) hold, yet the admissible h pushing along βė + γe with magnitude
/// min(η1|e|, η2|ė|) drives |e| from 0.1 to about 1e7 within 5 s.
#[test]
fn model_counterexample_printed_conditions_hold_yet_admissible_h_diverges() {
    let arm = Arm::paper(1).unwrap();
    let bound = UncertaintyBound::both(5.0, 5.0).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap();
    let printed = c.printed_at(PaperParameters::new(5.0, 3.0, 1.0).unwrap());
    assert!(printed.certified);
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0)];
    let adversary = Adversary::new(&printed, &arm, &target).unwrap();
    // The adversary's direction is βė + γe for the paper's V.
    let dh = adversary.eval(&arm, &[target[0].x + 0.1, target[0].y], &[0.2, 0.0]);
    let v = [3.0 * 0.2 + 0.1, 0.0];
    assert!((dh[0] - 0.5).abs() < 1e-12 && dh[1].abs() < 1e-12, "{dh:?} vs {v:?}");
    let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let init = ArmState::from_kappa(&[target[0] + Vector2::new(0.1, 0.0)]).unwrap();
    let traj = Simulation::new(&arm, &adversary, &mut pd)
        .integrator(ExplicitRk::dopri5(1e-9, 1e-12).unwrap())
        .time_span(0.0, 5.0)
        .output_interval(0.01)
        .initial_state(init)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let last = traj.len() - 1;
    let e_end = (traj.kappa(last, 0) - target[0]).norm();
    eprintln!("|e(5)| = {e_end:e}");
    assert!(e_end > 1e6 && e_end < 1e8, "|e(5)| = {e_end:e}");
    // The sound checks refuse these gains for η = 5.
    assert!(!c.corrected().certified);
    assert!(!c.tight().unwrap().certified);
}

/// An open-loop unstable plant (EI* < 0) with zero gains: the printed conditions still admit
/// a witness (large α), while the arm diverges under any admissible h — here h ≡ 0 and a
/// random admissible h.
#[test]
fn zero_gain_unstable_plant_satisfies_printed_conditions_but_diverges() {
    let seg = Segment::new(SegmentParams { stiffness: 0.1, length: 1.0, ..SegmentParams::default() }).unwrap();
    assert!(seg.effective_stiffness() < 0.0);
    let arm = Arm::uniform(2, seg).unwrap();
    let bound = UncertaintyBound::both(0.05, 0.05).unwrap();
    let c = Certifier::with_bound(&arm, 0.0, 0.0, bound).unwrap();
    let printed = c.printed();
    assert!(printed.certified, "{printed:?}");
    let w = printed.paper.unwrap();
    assert!(w.alpha > 0.0 && w.beta > 2.0 && (w.gamma - 1.0).abs() < 1e-15);
    // The witness really satisfies (16)–(18) when re-evaluated.
    assert!(c.printed_at(w).slacks.iter().take(4).all(|s| s.value > 0.0));
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    let random = RandomAdmissible::new(bound, &target, 7).unwrap();
    for h in [&NoH as &dyn HModel, &random] {
        let mut pd = PdFeedforward::linear(&arm, 0.0, 0.0, &target).unwrap();
        let init = ArmState::from_kappa(&[target[0] + Vector2::new(0.01, 0.0), target[1]]).unwrap();
        let traj = Simulation::new(&arm, h, &mut pd)
            .time_span(0.0, 20.0)
            .initial_state(init)
            .run()
            .unwrap()
            .completed()
            .unwrap();
        let e_end = (traj.kappa(traj.len() - 1, 0) - target[0]).norm();
        assert!(e_end > 100.0, "|e(20)| = {e_end}");
    }
    // The sound checks say why: the nominal loop is unstable.
    assert!(matches!(c.corrected().failure, Some(Failure::NominalUnstable { .. })));
    assert!(matches!(c.tight().unwrap().failure, Some(Failure::NominalUnstable { .. })));
}

/// (16) gets *easier* as η1 grows: the sign error theory.md §4.3 points out.
#[test]
fn larger_uncertainty_makes_printed_condition_16_easier() {
    let arm = Arm::paper(1).unwrap();
    let p = PaperParameters::new(5.0, 3.0, 1.0).unwrap();
    let s16 = |eta: f64| {
        let c = Certifier::with_bound(&arm, 1.0, 1.0, UncertaintyBound::both(eta, 0.1).unwrap()).unwrap();
        slack(&c.printed_at(p), "(16)")
    };
    assert!(s16(10.0) > s16(1.0) && s16(1.0) > s16(0.0));
    assert!((s16(1.0) - s16(0.0) - 4.0).abs() < 1e-12); // +2γη1/l = 4 per unit η1
}

#[test]
fn lp_solves_known_problems_exactly() {
    // max min(α, β, γ) on the simplex: 1/3 at the centre.
    let opt = max_min_slack(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], &[]).unwrap();
    assert!((opt.t - 1.0 / 3.0).abs() < 1e-14);
    assert!(opt.x.iter().all(|v| (v - 1.0 / 3.0).abs() < 1e-14));
    // max min(α − 2γ, β − γ) on the simplex: both rows improve as γ → 0, so γ = 0 and
    // α = β = 1/2, t = 1/2.
    let opt = max_min_slack(&[[1.0, 0.0, -2.0], [0.0, 1.0, -1.0]], &[]).unwrap();
    assert!((opt.t - 0.5).abs() < 1e-14, "{opt:?}"); // γ = 0, α = β = 1/2
    // Contradictory plain rows: nothing feasible.
    assert!(max_min_slack(&[[1.0, 0.0, 0.0]], &[[-1.0, -1.0, -1.0]]).is_none());
    // Empty or non-finite input.
    assert!(max_min_slack(&[], &[]).is_none());
    assert!(max_min_slack(&[[f64::NAN, 0.0, 0.0]], &[]).is_none());
}

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 50, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

/// The vertex-enumeration LP (with constraint generation beyond 16 rows) is never beaten by
/// a dense grid on the simplex, and its optimum is attained by its own witness.
#[test]
fn lp_optimum_dominates_dense_grid_and_is_attained_by_witness() {
    runner(300, 3)
        .run(&prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 1..40), |rows| {
            let opt = max_min_slack(&rows, &[]).unwrap();
            let val = |x: [f64; 3]| {
                rows.iter().map(|r| r[0] * x[0] + r[1] * x[1] + r[2] * x[2]).fold(f64::INFINITY, f64::min)
            };
            prop_assert!((val(opt.x) - opt.t).abs() < 1e-9, "witness {} vs t {}", val(opt.x), opt.t);
            prop_assert!((opt.x.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let n = 60;
            for i in 0..=n {
                for j in 0..=n - i {
                    let x = [i as f64 / n as f64, j as f64 / n as f64, (n - i - j) as f64 / n as f64];
                    prop_assert!(val(x) <= opt.t + 1e-9);
                }
            }
            Ok(())
        })
        .unwrap();
}

/// Over random plants (including open-loop unstable ones) and zero gains, the printed LP
/// finds a witness nearly always: the −α terms make (16)–(17) vacuous.
#[test]
fn printed_conditions_admit_a_witness_for_random_plants_even_with_zero_gains() {
    runner(300, 5)
        .run(
            &(0.01f64..0.2, 0.0f64..1.0, 0.0f64..2.0, 0.05f64..5.0, 0.2f64..1.5, 0.0f64..10.0, 0.0f64..10.0),
            |(ip, b, c, ei, l, eta1, eta2)| {
                let seg = Segment::new(SegmentParams {
                    inertia_density: ip,
                    damping: b,
                    elastic: c,
                    stiffness: ei,
                    length: l,
                })
                .unwrap();
                let arm = Arm::uniform(1, seg).unwrap();
                let cert = Certifier::with_bound(&arm, 0.0, 0.0, UncertaintyBound::both(eta1, eta2).unwrap())
                    .unwrap()
                    .printed();
                prop_assert!(cert.certified, "no witness for {seg:?}");
                Ok(())
            },
        )
        .unwrap();
}
