//! The corrected conditions (29′)–(30′) re-derived from (27): the derivation checked against
//! V̇ computed directly from the dynamics (12), and the search against the figures of theory.md §5.5.

use flexarm::prelude::*;
use flexarm::stability::Failure;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 50, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

fn min_slack(c: &Certificate, prefix: &str) -> f64 {
    c.slacks.iter().filter(|s| s.name.starts_with(prefix)).map(|s| s.value).fold(f64::INFINITY, f64::min)
}

/// theory.md §5.5: the best (α, β, γ) certify 0.107 /s on |x| with the sharper envelope, and
/// 0.053 /s with (34) as printed (half the exponent). Tolerance 0.5% (the figures are
/// quoted to 3 digits; an independent scipy LP bisection gives 0.1070674).
#[test]
fn sanity_case_corrected_rate_matches_model_md() {
    let arm = Arm::paper(2).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(1.0, 0.3).unwrap()).unwrap();
    let cert = c.corrected();
    assert!(cert.is_guarantee());
    assert!((cert.state_rate() - 0.107).abs() / 0.107 < 5e-3, "{}", cert.state_rate());
    assert!((cert.state_rate() - 0.1070674).abs() < 1e-6, "{}", cert.state_rate());
    // (34) as printed, V(t) ≤ V(0)e^{−(m*/M*)t}: half the V exponent, a quarter on |x|.
    let printed_34_state_rate = 0.25 * cert.rate;
    assert!((printed_34_state_rate - 0.0535).abs() / 0.0535 < 5e-3, "{printed_34_state_rate}");
    // The tight certificate is 23 times better here.
    assert!(c.tight().unwrap().rate > 20.0 * cert.rate);
    // The witness, re-evaluated, satisfies every condition.
    let again = c.corrected_at(cert.paper.unwrap());
    assert!(again.certified && again.slacks.iter().all(|s| s.value > 0.0));
}

/// With C = 0 available, the corrected `Both` conditions reduce to EI* + c*K1 > 2η1/l and
/// b + c*K2 > 2η2/l (theory.md §4.5): the search certifies just inside, not just outside.
#[test]
fn corrected_both_boundary_is_stiffness_and_damping_beating_uncertainty() {
    let arm = Arm::paper(1).unwrap();
    let s = Segment::default();
    let (k1, k2) = (20.0, 8.0);
    let stiff = s.effective_stiffness() + s.input_gain() * k1; // 7.8
    let damp = s.damping() + s.input_gain() * k2; // 2.1
    let l = s.length();
    for (f1, f2, expect) in [(0.97, 0.5, true), (0.5, 0.97, true), (1.03, 0.5, false), (0.5, 1.03, false)] {
        let bound = UncertaintyBound::both(f1 * stiff * l / 2.0, f2 * damp * l / 2.0).unwrap();
        let cert = Certifier::with_bound(&arm, k1, k2, bound).unwrap().corrected();
        assert_eq!(cert.certified, expect, "f1={f1} f2={f2}: {cert:?}");
    }
}

/// The weighted Young split pays off for class `Sum`, whose cross term (2/l)(βη1 + γη2)
/// cannot be cancelled by α: the paper's ε = 1/4 certifies nothing where the search certifies.
#[test]
fn weighted_young_split_certifies_sum_case_that_epsilon_quarter_cannot() {
    let arm = Arm::paper(1).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::sum(0.5, 0.2).unwrap()).unwrap();
    let quarter = c.corrected_with_epsilon(0.25).unwrap();
    let best = c.corrected();
    assert!(!quarter.certified);
    assert!(best.is_guarantee(), "{best:?}");
    let eps = best.paper.unwrap().epsilon;
    // The ε = 1/4 failure reports how far the uncertainty would have to shrink.
    let big = c.rebound(UncertaintyBound::sum(5.0, 2.0).unwrap()).corrected();
    let Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(s) }) = big.failure else {
        panic!("expected a scale, got {:?}", big.failure);
    };
    assert!(s > 0.1 && s < 1.0, "{s}");
    assert!(c.rebound(UncertaintyBound::sum(0.99 * s * 5.0, 0.99 * s * 2.0).unwrap()).corrected().certified);
    assert!(!c.rebound(UncertaintyBound::sum(1.2 * s * 5.0, 1.2 * s * 2.0).unwrap()).corrected().certified);
    assert!(eps > 0.5 && eps < 2.0, "ε = {eps}");
    assert!(matches!(c.corrected_with_epsilon(-1.0), Err(Error::InvalidParameter { .. })));
}

#[test]
fn corrected_reports_nominal_instability_and_invalid_parameters() {
    let soft = Segment::new(SegmentParams { stiffness: 0.1, length: 1.0, ..SegmentParams::default() }).unwrap();
    let arm = Arm::uniform(1, soft).unwrap();
    let c = Certifier::with_bound(&arm, 0.0, 0.0, UncertaintyBound::zero()).unwrap();
    assert!(matches!(c.corrected().failure, Some(Failure::NominalUnstable { segment: 0, .. })));
    assert!(matches!(PaperParameters::new(-1.0, 1.0, 1.0), Err(Error::InvalidParameter { .. })));
    assert!(matches!(PaperParameters::with_epsilon(1.0, 1.0, 1.0, 0.0), Err(Error::InvalidParameter { .. })));
    assert!(matches!(
        Certifier::with_bound(&arm, f64::NAN, 0.0, UncertaintyBound::zero()),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        Certifier::with_bound(&arm, 1.0, -2.0, UncertaintyBound::zero()),
        Err(Error::InvalidParameter { .. })
    ));
}

/// The printed bound (28) with δ1, δ2 of (29)–(30) is false: at e = 0, Δh = 0 and K = 0 the
/// true V̇ = −(bβ − γI_p)|ė|², while (30) claims the coefficient 2βEI* − α + bγ.
#[test]
fn printed_delta_bound_28_is_violated_while_corrected_one_holds() {
    let arm = Arm::paper(1).unwrap();
    let c = Certifier::with_bound(&arm, 0.0, 0.0, UncertaintyBound::zero()).unwrap();
    let p = PaperParameters::new(5.0, 3.0, 1.0).unwrap();
    let printed = c.printed_at(p);
    let d2_printed = printed.slacks.iter().find(|s| s.name.starts_with("delta2 (30)")).unwrap().value;
    let s = Segment::default();
    let vdot_coeff = -(s.damping() * 3.0 - s.inertia_density()); // V̇/|ė|² at e = 0
    assert!(vdot_coeff > -d2_printed, "printed (28) would need {vdot_coeff} ≤ {}", -d2_printed);
    let d2 = min_slack(&c.corrected_at(p), "delta2 (30')");
    assert!(vdot_coeff <= -d2 + 1e-12);
}

/// The derivation, checked independently: for random non-uniform arms, gains, (α, β, γ, ε),
/// both classes, random states and random admissible Δh (random direction, and the worst
/// direction along (2/l_i)(βė_i + γe_i)), V̇ computed from the dynamics (12) never exceeds
/// −δ1‖e‖² − δ2‖ė‖² with the corrected δ's.
#[test]
fn corrected_deltas_bound_vdot_computed_from_dynamics_for_random_admissible_dh() {
    let seg = (0.01f64..0.2, 0.0f64..1.0, 0.0f64..2.0, 0.2f64..5.0, 0.2f64..1.0).prop_map(|(ip, b, c, ei, l)| {
        Segment::new(SegmentParams { inertia_density: ip, damping: b, elastic: c, stiffness: ei, length: l }).unwrap()
    });
    let strategy = (
        prop::collection::vec(seg, 1..4),
        (0.0f64..50.0, 0.0f64..20.0, 0.0f64..3.0, 0.0f64..2.0, any::<bool>()),
        (0.01f64..100.0, 0.01f64..20.0, 0.01f64..5.0, 0.01f64..10.0),
        prop::collection::vec(-1.0f64..1.0, 18),
        (0.0f64..1.0, any::<bool>()),
    );
    runner(1500, 11)
        .run(&strategy, |(segs, (k1, k2, eta1, eta2, sum), (alpha, beta, gamma, eps), r, (mag, worst))| {
            let n = segs.len();
            let arm = Arm::new(segs.clone()).unwrap();
            let bound =
                if sum { UncertaintyBound::sum(eta1, eta2) } else { UncertaintyBound::both(eta1, eta2) }.unwrap();
            let c = Certifier::with_bound(&arm, k1, k2, bound).unwrap();
            let cert = c.corrected_at(PaperParameters::with_epsilon(alpha, beta, gamma, eps).unwrap());
            let (d1, d2) = (min_slack(&cert, "delta1 (29')"), min_slack(&cert, "delta2 (30')"));
            let e: Vec<f64> = r[..2 * n].to_vec();
            let de: Vec<f64> = r[6..6 + 2 * n].to_vec();
            let (ne, nde) = (e.iter().map(|x| x * x).sum::<f64>().sqrt(), de.iter().map(|x| x * x).sum::<f64>().sqrt());
            let dir: Vec<f64> = if worst {
                (0..2 * n).map(|k| 2.0 / segs[k / 2].length() * (beta * de[k] + gamma * e[k])).collect()
            } else {
                r[12..12 + 2 * n].to_vec()
            };
            let nd = dir.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
            let m = mag * bound.max_magnitude(ne, nde);
            let mut vdot = 0.0;
            for k in 0..2 * n {
                let s = &segs[k / 2];
                let dh = m * dir[k] / nd;
                let ip_edd = -(s.damping() + s.input_gain() * k2) * de[k]
                    - (s.effective_stiffness() + s.input_gain() * k1) * e[k]
                    + 2.0 / s.length() * dh;
                // (26): V̇ = α eᵀė + β ėᵀ(I_p ë) + γ I_p |ė|² + γ eᵀ(I_p ë)
                vdot += alpha * e[k] * de[k]
                    + beta * de[k] * ip_edd
                    + gamma * s.inertia_density() * de[k] * de[k]
                    + gamma * e[k] * ip_edd;
            }
            let bound_rhs = -d1 * ne * ne - d2 * nde * nde;
            let scale = 1.0 + vdot.abs() + bound_rhs.abs();
            prop_assert!(vdot <= bound_rhs + 1e-10 * scale, "V̇ = {vdot} > {bound_rhs} (δ1 = {d1}, δ2 = {d2})");
            Ok(())
        })
        .unwrap();
}

/// The search never does worse than the paper's fixed split ε = 1/4.
#[test]
fn corrected_search_is_at_least_as_good_as_fixed_quarter_split() {
    let strategy = (0.0f64..60.0, 0.0f64..30.0, 0.0f64..1.0, 0.0f64..0.5, any::<bool>());
    runner(60, 13)
        .run(&strategy, |(k1, k2, eta1, eta2, sum)| {
            let arm = Arm::paper(1).unwrap();
            let bound =
                if sum { UncertaintyBound::sum(eta1, eta2) } else { UncertaintyBound::both(eta1, eta2) }.unwrap();
            let c = Certifier::with_bound(&arm, k1, k2, bound).unwrap();
            let best = c.corrected();
            let quarter = c.corrected_with_epsilon(0.25).unwrap();
            prop_assert!(best.rate >= quarter.rate * (1.0 - 1e-6), "{} < {}", best.rate, quarter.rate);
            prop_assert!(!quarter.certified || best.certified);
            Ok(())
        })
        .unwrap();
}

/// Reviewer's repro: for large η the LP's tolerance grows with the row magnitudes and it
/// reported `t > 0` at infeasible points, so `corrected()` claimed a max scale of
/// 0.99999999907 while 0.5, 0.1 and 1e-3 all fail. The reported scale must itself certify
/// (exact re-evaluation by `corrected()` / `corrected_at`), and it can never exceed the
/// necessary condition of theory.md §4.5: `EI* + c*K1 > 2η1/l` and `b + c*K2 > 2η2/l`. (At
/// η ~ 1e10 a bisection on [0, 1] with absolute resolution 1e-9 also reported 0.)
#[test]
fn corrected_max_scale_for_large_eta_certifies_and_respects_the_necessary_bound() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    let (k1, k2) = (20.0, 8.0);
    for (eta1, eta2) in [(1e6, 3e5), (1e4, 3e3), (1e8, 1e8), (1e10, 3e9)] {
        let bound = UncertaintyBound::both(eta1, eta2).unwrap();
        let c = Certifier::with_bound(&arm, k1, k2, bound).unwrap();
        let cert = c.corrected();
        assert!(!cert.certified);
        let Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(s) }) = cert.failure else {
            panic!("expected UncertaintyTooLarge, got {:?}", cert.failure);
        };
        let stiff = seg.effective_stiffness() + seg.input_gain() * k1;
        let damp = seg.damping() + seg.input_gain() * k2;
        let necessary = (stiff * seg.length() / (2.0 * eta1)).min(damp * seg.length() / (2.0 * eta2));
        assert!(s > 0.0 && s < necessary, "({eta1:e}, {eta2:e}): {s} vs necessary {necessary}");
        // Not uselessly small either: the C = 0 reduction is nearly attainable.
        assert!(s > 0.5 * necessary, "({eta1:e}, {eta2:e}): {s} vs necessary {necessary}");
        let at = c.rebound(UncertaintyBound::both(s * eta1, s * eta2).unwrap()).corrected();
        assert!(at.is_guarantee(), "({eta1:e}, {eta2:e}) at scale {s}: {:?}", at.failure);
        let again = c.rebound(at.bound).corrected_at(at.paper.unwrap());
        assert!(again.certified && again.slacks.iter().all(|x| x.value > 0.0));
    }
}
