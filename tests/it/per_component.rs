//! Per-component gains (`k_θ ≠ k_q` on a segment) in every certificate, against
//! independent references: the closed-form decay of each component's own 2×2 loop, the
//! per-segment path on an arm that carries the same loops as whole segments, the
//! independently integrated one-period map of a zero-order hold, and simulations of the
//! claim under the hardest admissible h for the returned `P` and random admissible h.

use flexarm::control::Gains;
use flexarm::model::ParameterBox;
use flexarm::prelude::*;
use flexarm::stability::{
    Adversary, Certifier, Failure, LoopCertificate, LoopCertifier, LoopUncertainty, RobustCertifier,
};

use crate::common::{loop_decay as decay, spectral_radius};
use crate::stability_loop::{admissible, assert_bound_holds, starts, worst_ratio};
use crate::stability_robust::cell_of;
use crate::stability_sampled::independent_phi;

/// Two segments, θ and q gains differing on both: `[[20, 12], [15, 18]]`, `[[8, 3], [6, 7]]`.
fn split_gains() -> Gains {
    Gains::per_component(&[[20.0, 12.0], [15.0, 18.0]], &[[8.0, 3.0], [6.0, 7.0]]).unwrap()
}

/// The `(k1, k2)` pairs of `split_gains`, flat layout.
const PAIRS: [(f64, f64); 4] = [(20.0, 8.0), (12.0, 3.0), (15.0, 6.0), (18.0, 7.0)];

fn target(n: usize) -> Vec<Vector2<f64>> {
    vec![Vector2::new(-PI / 14.0, -PI / 24.0); n]
}

#[test]
fn one_segment_tight_rate_at_eta_zero_is_twice_the_slower_components_closed_form_decay() {
    let arm = Arm::paper(1).unwrap();
    let s = arm.segments()[0];
    let zero = UncertaintyBound::both(0.0, 0.0).unwrap();
    for (theta, q) in [((20.0, 8.0), (12.0, 3.0)), ((5.0, 12.0), (30.0, 2.0)), ((20.0, 8.0), (20.0, 2.0))] {
        let gains = Gains::per_component(&[[theta.0, q.0]], &[[theta.1, q.1]]).unwrap();
        let cert = Certifier::with_gains(&arm, &gains, zero).unwrap().tight().unwrap();
        assert!(cert.certified, "{theta:?} {q:?}: {:?}", cert.failure);
        let bound = 2.0 * decay(&s, theta.0, theta.1).min(decay(&s, q.0, q.1));
        // The tolerance of the per-segment test: within 0.1 % of the closed form, never above.
        assert!(cert.rate <= bound * (1.0 + 1e-12) && cert.rate >= 0.999 * bound, "{} vs {bound}", cert.rate);
        // One P per component, and they differ.
        assert!(cert.is_per_component() && cert.lyapunov.len() == 2);
        let [p_theta, p_q] = cert.component_lyapunov()[0];
        assert_ne!(p_theta, p_q);
        assert_eq!(cert.limiting_segment(), Some(0));
        assert!(cert.slacks.iter().any(|s| s.name.ends_with("seg 0 q")), "{:?}", cert.slacks);
    }
}

#[test]
fn per_component_rows_with_equal_entries_give_the_bits_of_the_scalar_path() {
    let arm = Arm::paper(2).unwrap();
    let rows = Gains::per_component(&[[20.0, 20.0]; 2], &[[8.0, 8.0]; 2]).unwrap();
    for bound in [UncertaintyBound::both(1.0, 0.3).unwrap(), UncertaintyBound::component_sum(0.5, 0.2).unwrap()] {
        let scalar = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap().all().unwrap();
        let by_rows = Certifier::with_gains(&arm, &rows, bound).unwrap().all().unwrap();
        assert_eq!(scalar, by_rows);
        assert!(!by_rows[2].is_per_component() && by_rows[2].lyapunov.len() == 2);
    }
    let t = target(2);
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let scalar = PdFeedforward::new(&arm, 20.0, 8.0, &t, &NoH).unwrap();
    let by_rows = PdFeedforward::with_gains(&arm, rows, &t, &NoH).unwrap();
    let cert = |law: &dyn Controller| LoopCertifier::new(&arm, &h, law, LoopUncertainty::model()).unwrap().certify();
    assert_eq!(cert(&scalar).unwrap(), cert(&by_rows).unwrap());
    let (s, r) = (Sampled::new(scalar.clone(), 0.01).unwrap(), Sampled::new(by_rows.clone(), 0.01).unwrap());
    assert_eq!(cert(&s).unwrap(), cert(&r).unwrap());
    let (s, r) = (Saturated::new(scalar.clone(), 5.0).unwrap(), Saturated::new(by_rows.clone(), 5.0).unwrap());
    assert_eq!(cert(&s).unwrap(), cert(&r).unwrap());
    let plants = ParameterBox::new(None, None, Some([0.72, 0.88]), Some([1.8, 2.2]), None).unwrap();
    let robust = |law: &dyn Controller| {
        RobustCertifier::new(&arm, &h, law, LoopUncertainty::model(), plants).unwrap().certify().unwrap()
    };
    assert_eq!(robust(&scalar), robust(&by_rows));
}

#[test]
fn a_segment_with_two_component_loops_certifies_as_two_segments_carrying_those_loops() {
    // The checks are sums over components of one 2×2 loop each: one segment whose θ and q
    // have their own gains is the same problem as two equal segments with those gains as
    // per-segment gains (the per-segment path), under the same stacked class.
    let one = Arm::paper(1).unwrap();
    let two = Arm::paper(2).unwrap();
    let split = Gains::per_component(&[[20.0, 12.0]], &[[8.0, 3.0]]).unwrap();
    let per_segment = Gains::per_segment(&[20.0, 12.0], &[8.0, 3.0]).unwrap();
    for bound in [UncertaintyBound::both(1.0, 0.3).unwrap(), UncertaintyBound::sum(0.5, 0.2).unwrap()] {
        let a = Certifier::with_gains(&one, &split, bound).unwrap();
        let b = Certifier::with_gains(&two, &per_segment, bound).unwrap();
        let (ta, tb) = (a.tight().unwrap(), b.tight().unwrap());
        assert!(ta.certified && tb.certified);
        assert_eq!(ta.rate, tb.rate);
        assert_eq!(ta.lyapunov, tb.lyapunov, "P_theta, P_q of the segment are P_0, P_1 of the two segments");
        let (ca, cb) = (a.corrected(), b.corrected());
        assert_eq!((ca.certified, ca.rate, ca.paper, ca.margin), (cb.certified, cb.rate, cb.paper, cb.margin));
        assert_eq!(ca.failure, cb.failure);
        assert_eq!(a.max_uncertainty_scale(), b.max_uncertainty_scale());
    }
}

#[test]
fn the_printed_conditions_are_not_evaluated_for_differing_components_and_say_why() {
    let arm = Arm::paper(2).unwrap();
    let gains = Gains::per_component(&[[20.0, 20.0], [15.0, 18.0]], &[[8.0, 8.0], [6.0, 7.0]]).unwrap();
    let c = Certifier::with_gains(&arm, &gains, UncertaintyBound::both(1.0, 0.3).unwrap()).unwrap();
    let printed = c.printed();
    assert!(!printed.certified && !printed.sound && printed.margin == 0.0);
    match &printed.failure {
        Some(Failure::NotApplicable { reason }) => {
            assert!(reason.contains("segment 1") && reason.contains("k_theta = k_q"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    let at = c.printed_at(flexarm::stability::PaperParameters::new(10.0, 2.0, 0.5).unwrap());
    assert!(!at.certified && matches!(at.failure, Some(Failure::NotApplicable { .. })));
}

#[test]
fn per_component_tight_and_corrected_certificates_hold_against_their_adversary_and_random_h() {
    let arm = Arm::paper(2).unwrap();
    let gains = split_gains();
    let t = target(2);
    let bounds = [
        UncertaintyBound::both(1.0, 0.3).unwrap(),
        UncertaintyBound::sum(0.5, 0.2).unwrap(),
        UncertaintyBound::component_both(1.0, 0.3).unwrap(),
    ];
    let starts = [
        ArmState::new(&[Vector2::new(0.1, -0.3), Vector2::new(-0.2, 0.0)], &[Vector2::new(0.5, 0.0); 2]).unwrap(),
        ArmState::new(&[Vector2::new(-0.6, 0.4); 2], &[Vector2::new(0.0, -2.0); 2]).unwrap(),
    ];
    for bound in bounds {
        let c = Certifier::with_gains(&arm, &gains, bound).unwrap();
        let [_, corrected, tight] = c.all().unwrap();
        assert!(tight.certified && tight.is_per_component(), "{bound:?}: {:?}", tight.failure);
        // No component can decay faster than its own nominal loop.
        let slowest = PAIRS.iter().enumerate().map(|(k, &(k1, k2))| decay(&arm.segments()[k / 2], k1, k2));
        let slowest = slowest.fold(f64::INFINITY, f64::min);
        assert!(tight.rate <= 2.0 * slowest * (1.0 + 1e-12), "{} vs {}", tight.rate, 2.0 * slowest);
        let mut certs = vec![tight];
        if corrected.certified {
            assert!(corrected.rate <= certs[0].rate * (1.0 + 1e-9));
            certs.push(corrected);
        }
        for cert in &certs {
            let mut hs: Vec<Box<dyn HModel>> = vec![Box::new(Adversary::new(cert, &arm, &t).unwrap())];
            for seed in [5, 17] {
                hs.push(Box::new(RandomAdmissible::new(bound, &t, seed).unwrap()));
            }
            for h in &hs {
                for start in &starts {
                    let mut law = PdFeedforward::with_gains(&arm, gains.clone(), &t, &NoH).unwrap();
                    let run = Simulation::new(&arm, &**h, &mut law)
                        .integrator(ExplicitRk::dopri5(1e-10, 1e-12).unwrap())
                        .time_span(0.0, 2.0)
                        .output_interval(0.01)
                        .initial_state(start.clone())
                        .run()
                        .unwrap()
                        .completed()
                        .unwrap();
                    let check = cert.envelope(&run, &t).unwrap();
                    assert!(check.holds(1e-6), "{:?} {bound:?}: worst ratio {}", cert.method, check.worst_ratio);
                }
            }
        }
    }
}

/// The loop certificate of `law` on `arm` with h-model `h`.
fn loop_cert(arm: &Arm, h: &dyn HModel, law: &dyn Controller) -> LoopCertificate {
    LoopCertifier::new(arm, h, law, LoopUncertainty::model()).unwrap().certify().unwrap()
}

#[test]
fn a_per_component_loop_with_offsets_certifies_and_its_runs_satisfy_the_bound() {
    // The feedforward is computed for h = 0 on a plant with h: the loop rests off κ_d.
    let arm = Arm::paper(2).unwrap();
    let t = target(2);
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let law = PdFeedforward::with_gains(&arm, split_gains(), &t, &NoH).unwrap();
    let cert = loop_cert(&arm, &h, &law);
    assert!(cert.certified && cert.v_inf > 0.0, "{:?}", cert.reason);
    assert!(cert.p.iter().all(|p| p[0] != p[1]), "one P per component");
    let slowest = PAIRS.iter().enumerate().map(|(k, &(k1, k2))| decay(&arm.segments()[k / 2], k1, k2));
    assert!(cert.rate <= 2.0 * slowest.fold(f64::INFINITY, f64::min) * (1.0 + 1e-12));
    let worst = assert_bound_holds(&cert, &arm, &h, &law, &t, &starts(2), 3.0);
    eprintln!("per-component loop: rate {:.6} v_inf {:.3e} worst ratio {worst:.6}", cert.rate, cert.v_inf);
}

#[test]
fn a_per_component_sampled_loop_certifies_at_most_its_worst_components_limit_and_satisfies_the_bound() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    let t = target(2);
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    for period in [0.002, 0.01, 0.03] {
        // −2 ln ρ(Φ_T)/T per component, Φ_T integrated independently; the arm's is the worst.
        let limit = PAIRS
            .iter()
            .map(|&(k1, k2)| -2.0 * spectral_radius(&independent_phi(&seg, k1, k2, period)).ln() / period)
            .fold(f64::INFINITY, f64::min);
        let exact = Sampled::new(PdFeedforward::with_gains(&arm, split_gains(), &t, &NoH).unwrap(), period).unwrap();
        let nominal = loop_cert(&arm, &NoH, &exact);
        assert!(nominal.certified, "T = {period}: {:?}", nominal.reason);
        assert!(nominal.p.iter().all(|p| p[0] != p[1]), "one P per component");
        assert!(
            nominal.rate <= limit * (1.0 + 1e-9) && nominal.rate >= limit * (1.0 - 1e-6),
            "T = {period}: {} vs {limit}",
            nominal.rate
        );
        let w = assert_bound_holds(&nominal, &arm, &NoH, &exact, &t, &starts(2), 3.0);
        eprintln!("T = {period}: limit {limit:.4}, nominal rate {:.4}, worst {w:.4}", nominal.rate);
        let offset = Sampled::new(PdFeedforward::with_gains(&arm, split_gains(), &t, &NoH).unwrap(), period).unwrap();
        let cert = loop_cert(&arm, &h, &offset);
        if !cert.certified {
            assert!(cert.reason.as_deref().unwrap().starts_with("sampled loop"), "{:?}", cert.reason);
            eprintln!("T = {period}: with h refused: {:?}", cert.reason);
            continue;
        }
        assert!(cert.rate <= limit * (1.0 + 1e-9) && cert.v_inf > 0.0);
        let w = assert_bound_holds(&cert, &arm, &h, &offset, &t, &starts(2), 3.0);
        eprintln!("T = {period}: with h rate {:.4} v_inf {:.3e}, worst {w:.4}", cert.rate, cert.v_inf);
    }
}

#[test]
fn a_per_component_saturated_loop_certifies_a_sector_bound_its_runs_satisfy() {
    let arm = Arm::paper(2).unwrap();
    let t = target(2);
    let slowest = PAIRS.iter().enumerate().map(|(k, &(k1, k2))| decay(&arm.segments()[k / 2], k1, k2));
    let slowest = slowest.fold(f64::INFINITY, f64::min);
    for (h, limit) in [(None, 6.0), (Some(SineViscous::new(-0.3, -0.1).unwrap()), 5.0)] {
        let law = Saturated::new(PdFeedforward::with_gains(&arm, split_gains(), &t, &NoH).unwrap(), limit).unwrap();
        let hm: Box<dyn HModel> = match h {
            Some(h) => Box::new(h),
            None => Box::new(NoH),
        };
        let cert = loop_cert(&arm, &*hm, &law);
        assert!(cert.certified, "{:?}", cert.reason);
        assert!(cert.p.iter().all(|p| p[0] != p[1]), "one P per component");
        // The unsaturated loop is one vertex of the sector: its slowest component caps the rate.
        assert!(cert.rate <= 2.0 * slowest * (1.0 + 1e-12), "{} > {}", cert.rate, 2.0 * slowest);
        let mut big = starts(2);
        big.push(ArmState::new(&[Vector2::new(3.0, -2.0); 2], &[Vector2::new(-20.0, 10.0); 2]).unwrap());
        let worst = assert_bound_holds(&cert, &arm, &*hm, &law, &t, &big, 6.0);
        eprintln!("limit {limit}: rate {} region {:?} worst {worst}", cert.rate, cert.region);
    }
}

#[test]
fn a_per_component_robust_certificate_is_within_5_percent_of_the_grid_minimum_and_its_corners_obey_their_cells() {
    let arm = Arm::paper(2).unwrap();
    let t = target(2);
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let bound = h.bound(&arm).stacked();
    let u = LoopUncertainty::new(Some(bound), 0.0, 1.0).unwrap();
    let gains = split_gains();
    let law = PdFeedforward::with_gains(&arm, gains.clone(), &t, &h).unwrap();
    let (c_box, ei_box) = ([0.64, 0.96], [1.6, 2.4]);
    let plants = ParameterBox::new(None, None, Some(c_box), Some(ei_box), None).unwrap();
    let r = RobustCertifier::new(&arm, &h, &law, u, plants).unwrap().certify().unwrap();
    assert!(r.certified, "{:?}", r.reason);
    assert!(r.cells.iter().all(|c| c.p.iter().all(|p| p[0] != p[1])), "one P per component in every cell");
    // The per-plant tight rate on a 7 × 7 grid (both segments at the grid plant).
    let plant = |c: f64, ei: f64| {
        let s = Segment::new(SegmentParams { elastic: c, stiffness: ei, ..SegmentParams::default() }).unwrap();
        Arm::uniform(2, s).unwrap()
    };
    let mut grid = f64::INFINITY;
    for i in 0..7 {
        for j in 0..7 {
            let c = c_box[0] + (c_box[1] - c_box[0]) * i as f64 / 6.0;
            let ei = ei_box[0] + (ei_box[1] - ei_box[0]) * j as f64 / 6.0;
            let cert = Certifier::with_gains(&plant(c, ei), &gains, bound).unwrap().tight().unwrap();
            grid = grid.min(if cert.certified { cert.rate } else { 0.0 });
        }
    }
    eprintln!("per-component robust rate {:.6} over {} cells, grid minimum {grid:.6}", r.rate, r.cells.len());
    assert!(r.rate <= grid * (1.0 + 1e-9) && r.rate >= 0.95 * grid, "{} vs grid {grid}", r.rate);
    // Every corner plant, simulated, obeys the bound of its cell.
    let nominal = flexarm::model::params_array(SegmentParams::default());
    for (c, ei) in [(0.64, 1.6), (0.64, 2.4), (0.96, 1.6), (0.96, 2.4)] {
        let mut x = nominal;
        (x[2], x[3]) = (c, ei);
        let mut cert = cell_of(&r, &x).expect("a cell holds the corner");
        (cert.bound, cert.eta0) = u.effective(h.bound(&arm));
        let truth = plant(c, ei);
        let start = ArmState::new(&[Vector2::new(0.3, -0.3); 2], &[Vector2::new(1.0, 0.5); 2]).unwrap();
        let mut hs = admissible(&cert, &arm, &h, &t);
        hs.push(Box::new(h));
        for hh in &hs {
            let mut law = PdFeedforward::with_gains(&arm, gains.clone(), &t, &h).unwrap();
            let ratio = worst_ratio(&truth, &**hh, &mut law, &cert, &start, 3.0);
            assert!(ratio <= 1.0 + 1e-6, "corner ({c}, {ei}): ratio {ratio}");
        }
    }
}
