//! The tight certificate (theory.md §5) and the H∞ routines it rests on, against closed forms
//! and the sanity figures of theory.md §5.5.

use flexarm::control::Gains;
use flexarm::integrate::ExplicitRk;
use flexarm::prelude::*;
use flexarm::stability::hinf::{
    component_lmi_max_eigenvalue, component_peak, component_riccati, frequency_response_norm, hinf_norm, slowest_decay,
    sym2_eigenvalues,
};
use flexarm::stability::{Adversary, Failure, Multiplier};

fn sanity(bound: UncertaintyBound) -> Certifier {
    Certifier::with_bound(&Arm::paper(2).unwrap(), 20.0, 8.0, bound).unwrap()
}

/// theory.md §5.5: nominal slowest pole 4.118 /s; tight σ ≈ 2.455 /s on |x| (V-rate 4.91).
#[test]
fn sanity_case_tight_rate_matches_model_md_within_one_percent() {
    let c = sanity(UncertaintyBound::both(1.0, 0.3).unwrap());
    assert!((c.nominal_decay() - 4.118).abs() < 5e-4, "nominal {}", c.nominal_decay());
    let t = c.tight().unwrap();
    assert!(t.is_guarantee());
    let sigma = t.state_rate();
    assert!((sigma - 2.455).abs() / 2.455 < 0.01, "sigma = {sigma}");
    assert!((t.rate - 4.91).abs() / 4.91 < 0.01, "rate = {}", t.rate);
    // The certificate gives up at most 1e-4 relative to the bisection's σ.
    assert!(sigma > 2.4545 && sigma < 2.4550, "sigma = {sigma}");
}

/// Second-order `ωn²/(s² + 2ζωn s + ωn²)` peaks at `1/(2ζ√(1−ζ²))` for `ζ < 1/√2`.
#[test]
fn hinf_matches_second_order_resonant_peak_closed_form() {
    for &zeta in &[0.05f64, 0.1, 0.3, 0.5, 0.7] {
        for &wn in &[0.5, 1.0, 7.0, 40.0] {
            let exact = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
            let closed = component_peak(wn * wn, 2.0 * zeta * wn, wn * wn, 1.0, 0.0, 0.0);
            assert!((closed - exact).abs() / exact < 1e-12, "closed form zeta={zeta} wn={wn}: {closed} vs {exact}");
            let a = vec![vec![0.0, 1.0], vec![-wn * wn, -2.0 * zeta * wn]];
            let bb = hinf_norm(&a, &[0.0, wn * wn], &[vec![1.0, 0.0]], 1e-10).unwrap();
            assert!((bb - exact).abs() / exact < 1e-8, "Hamiltonian zeta={zeta} wn={wn}: {bb} vs {exact}");
        }
    }
    // Above ζ = 1/√2 there is no resonance: the peak is the DC gain 1.
    assert!((component_peak(1.0, 2.0 * 0.9, 1.0, 1.0, 0.0, 0.0) - 1.0).abs() < 1e-14);
}

/// Lightly damped stress: poles a distance ζωn from the imaginary axis, peak ≈ 1/(2ζ).
#[test]
fn hinf_lightly_damped_stress_case_near_imaginary_axis() {
    for &zeta in &[1e-3f64, 1e-4] {
        let wn = 3.0;
        let exact = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        let closed = component_peak(wn * wn, 2.0 * zeta * wn, wn * wn, 1.0, 0.0, 0.0);
        assert!((closed - exact).abs() / exact < 1e-9, "{closed} vs {exact}");
        let a = vec![vec![0.0, 1.0], vec![-wn * wn, -2.0 * zeta * wn]];
        let bb = hinf_norm(&a, &[0.0, wn * wn], &[vec![1.0, 0.0]], 1e-10).unwrap();
        assert!((bb - exact).abs() / exact < 1e-6, "zeta={zeta}: {bb} vs {exact}");
    }
}

/// The closed form with a derivative output and a shift equals the general routine on the
/// explicitly shifted system.
#[test]
fn closed_form_component_peak_agrees_with_hamiltonian_routine_on_shifted_systems() {
    let cases: [(f64, f64, f64, f64, f64, f64); 3] =
        [(156.0, 42.0, 80.0, 0.3, 0.09, 2.0), (9.0, 0.6, 2.0, 1.0, 0.5, 0.1), (4.0, 5.0, 1.0, 0.0, 2.0, 0.5)];
    for &(a0, a1, b2, q1, q2, s) in &cases {
        let a = vec![vec![s, 1.0], vec![-a0, s - a1]];
        let c = vec![vec![q1.sqrt(), 0.0], vec![0.0, q2.sqrt()]];
        let reference = hinf_norm(&a, &[0.0, b2], &c, 1e-11).unwrap();
        let closed = component_peak(a0, a1, b2, q1, q2, s);
        assert!((closed - reference).abs() / reference < 1e-8, "{closed} vs {reference}");
        // And both bound the response at sampled frequencies.
        for k in 0..200 {
            let w = 0.05 * k as f64;
            assert!(frequency_response_norm(&a, &[0.0, b2], &c, w).unwrap() <= closed * (1.0 + 1e-12));
        }
    }
}

#[test]
fn hinf_rejects_unstable_and_malformed_systems() {
    let a = vec![vec![0.0, 1.0], vec![1.0, -1.0]];
    assert!(matches!(hinf_norm(&a, &[0.0, 1.0], &[vec![1.0, 0.0]], 1e-9), Err(Error::Unsupported(_))));
    assert!(matches!(hinf_norm(&a, &[0.0], &[vec![1.0, 0.0]], 1e-9), Err(Error::DimensionMismatch { .. })));
    assert!(component_peak(1.0, -0.1, 1.0, 1.0, 0.0, 0.0).is_infinite());
    assert!(matches!(component_riccati(f64::NAN, 1.0, 1.0, 1.0, 1.0, 0.0), Err(Error::InvalidParameter { .. })));
    // Weights too large for the H∞ bound: no stable Lagrangian subspace, a typed error.
    assert!(matches!(component_riccati(1.0, 1.0, 1.0, 100.0, 100.0, 0.0), Err(Error::NoConvergence(_))));
    assert!((slowest_decay(156.0, 42.0) - 4.118057).abs() < 1e-6);
    assert!((slowest_decay(1.0, 0.2) - 0.1).abs() < 1e-15);
}

/// `P` from the Hamiltonian's stable subspace solves the Riccati equation.
#[test]
fn riccati_from_hamiltonian_solves_the_algebraic_riccati_equation() {
    let (a0, a1, b2, q1, q2, s) = (156.0, 42.0, 80.0, 0.2, 0.05, 1.0);
    assert!(component_peak(a0, a1, b2, q1, q2, s) < 1.0);
    let p = component_riccati(a0, a1, b2, q1, q2, s).unwrap();
    let ab = [[s, 1.0], [-a0, s - a1]];
    for i in 0..2 {
        for j in 0..2 {
            let pa: f64 = (0..2).map(|k| p[i][k] * ab[k][j] + ab[k][i] * p[k][j]).sum();
            let pbbp = p[i][1] * b2 * b2 * p[1][j];
            let q = if i == j { [q1, q2][i] } else { 0.0 };
            let res = pa + pbbp + q;
            assert!(res.abs() < 1e-9 * (1.0 + p[0][0].abs() * a0), "residual[{i}][{j}] = {res}");
        }
    }
    assert!(sym2_eigenvalues(&p).0 > 0.0);
    // At the Riccati solution the LMI matrix is singular and negative semidefinite.
    let eig = component_lmi_max_eigenvalue(&p, a0, a1, b2, q1, q2, s);
    assert!(eig.abs() < 1e-9, "{eig}");
}

/// Every returned tight certificate satisfies the S-procedure LMI, re-checked here from
/// the certificate's own P, multiplier and rate.
#[test]
fn returned_tight_certificate_satisfies_its_lmi_independently_rechecked() {
    for bound in [UncertaintyBound::both(1.0, 0.3).unwrap(), UncertaintyBound::sum(1.0, 0.3).unwrap()] {
        let c = sanity(bound);
        let t = c.tight().unwrap();
        assert!(t.certified);
        let s = Segment::default();
        let a0 = (s.effective_stiffness() + s.input_gain() * 20.0) / s.inertia_density();
        let a1 = (s.damping() + s.input_gain() * 8.0) / s.inertia_density();
        let b2 = 2.0 / (s.length() * s.inertia_density());
        let (q1, q2) = match t.multiplier.unwrap() {
            Multiplier::Theta(th) => (th * 1.0, (1.0 - th) * 0.09),
            Multiplier::Rho(r) => ((1.0 + r) * 1.0, (1.0 + 1.0 / r) * 0.09),
        };
        for p in &t.lyapunov {
            let eig = component_lmi_max_eigenvalue(p, a0, a1, b2, q1, q2, t.state_rate());
            assert!(eig <= 1e-10, "{bound:?}: {eig}");
            assert!(sym2_eigenvalues(p).0 > 0.0);
        }
    }
}

#[test]
fn sum_class_sanity_case_is_slower_than_both() {
    let both = sanity(UncertaintyBound::both(1.0, 0.3).unwrap()).tight().unwrap();
    let sum = sanity(UncertaintyBound::sum(1.0, 0.3).unwrap()).tight().unwrap();
    assert!(sum.certified && sum.rate < both.rate);
    // Independent check with a dense multiplier grid (the ρ split of theory.md §5.2), 1e-3 relative.
    assert!((sum.state_rate() - 1.06774).abs() / 1.06774 < 1e-3, "{}", sum.state_rate());
}

#[test]
fn zero_uncertainty_certifies_the_nominal_decay() {
    let t = sanity(UncertaintyBound::zero()).tight().unwrap();
    let nominal = sanity(UncertaintyBound::zero()).nominal_decay();
    assert!(t.is_guarantee());
    assert!(t.state_rate() < nominal && t.state_rate() > nominal * 0.999, "{} vs {nominal}", t.state_rate());
}

#[test]
fn nominally_unstable_loop_is_reported_with_its_segment() {
    // EI* = 0.1/1 − 0.4 = −0.3 < 0 and no feedback.
    let soft = Segment::new(SegmentParams { stiffness: 0.1, length: 1.0, ..SegmentParams::default() }).unwrap();
    let arm = Arm::new(vec![Segment::default(), soft]).unwrap();
    let c = Certifier::with_bound(&arm, 0.0, 0.0, UncertaintyBound::both(0.1, 0.1).unwrap()).unwrap();
    let t = c.tight().unwrap();
    assert!(!t.certified);
    match t.failure {
        Some(Failure::NominalUnstable { segment, component, slowest_decay }) => {
            assert_eq!(segment, 1);
            assert_eq!(component, None, "both components share the loop");
            assert!(slowest_decay < 0.0);
        }
        f => panic!("expected NominalUnstable, got {f:?}"),
    }
    assert_eq!(c.max_uncertainty_scale(), None);
}

#[test]
fn a_nominally_unstable_component_is_reported_with_its_segment_and_component() {
    // Segment 1 has EI* = 0.1/1 − 0.5·1·0.8 = −0.3: with k1 = 5 its θ loop
    // I_p s² + (b + c*k2) s + (EI* + c*k1) has positive coefficients (stable), with k1 = 0
    // its q loop keeps a negative constant term, so one real pole is positive. The two
    // components are separate loops, and the failure must name the unstable one.
    let soft = Segment::new(SegmentParams { stiffness: 0.1, length: 1.0, ..SegmentParams::default() }).unwrap();
    let arm = Arm::new(vec![Segment::default(), soft]).unwrap();
    let stiff_q = soft.effective_stiffness() + soft.input_gain() * 0.0;
    let stiff_theta = soft.effective_stiffness() + soft.input_gain() * 5.0;
    assert!(stiff_q < 0.0 && stiff_theta > 0.0, "{stiff_q}, {stiff_theta}");
    let gains = Gains::per_component(&[[5.0, 5.0], [5.0, 0.0]], &[[1.0, 1.0], [1.0, 1.0]]).unwrap();
    let c = Certifier::with_gains(&arm, &gains, UncertaintyBound::both(0.1, 0.1).unwrap()).unwrap();
    let t = c.tight().unwrap();
    assert!(!t.certified);
    match t.failure {
        Some(Failure::NominalUnstable { segment, component, slowest_decay }) => {
            assert_eq!((segment, component.as_deref()), (1, Some("q")));
            assert!(slowest_decay < 0.0);
        }
        f => panic!("expected NominalUnstable, got {f:?}"),
    }
}

/// When the uncertainty is too large the reported scale is the boundary: 0.999× certifies,
/// 1.001× does not.
#[test]
fn too_large_uncertainty_reports_the_largest_certifiable_scale() {
    for bound in [UncertaintyBound::both(20.0, 6.0).unwrap(), UncertaintyBound::sum(8.0, 2.0).unwrap()] {
        let c = sanity(bound);
        let t = c.tight().unwrap();
        assert!(!t.certified, "{bound:?}");
        let Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(s) }) = t.failure else {
            panic!("expected UncertaintyTooLarge, got {:?}", t.failure);
        };
        assert!(s > 0.0 && s < 1.0);
        assert!((c.max_uncertainty_scale().unwrap() - s).abs() < 1e-12);
        let scaled = |f: f64| UncertaintyBound::new(bound.class(), f * s * bound.eta1(), f * s * bound.eta2()).unwrap();
        assert!(c.rebound(scaled(0.999)).tight().unwrap().certified);
        assert!(!c.rebound(scaled(1.001)).tight().unwrap().certified);
    }
}

/// Non-uniform arms: each distinct segment gets its own P, the rate is the worst segment's
/// (never better than the weakest segment certified alone).
#[test]
fn non_uniform_arm_certifies_each_segment_and_reports_the_worst() {
    let stiff = Segment::new(SegmentParams { stiffness: 4.0, damping: 0.8, ..SegmentParams::default() }).unwrap();
    let soft = Segment::new(SegmentParams { stiffness: 1.0, length: 0.7, ..SegmentParams::default() }).unwrap();
    let bound = UncertaintyBound::both(1.0, 0.3).unwrap();
    let arm = Arm::new(vec![stiff, soft, stiff]).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap();
    let t = c.tight().unwrap();
    assert!(t.is_guarantee());
    assert_eq!(t.lyapunov.len(), 3);
    assert_eq!(t.lyapunov[0], t.lyapunov[2]);
    assert_ne!(t.lyapunov[0], t.lyapunov[1]);
    let alone = |s: Segment| Certifier::with_bound(&Arm::uniform(1, s).unwrap(), 20.0, 8.0, bound).unwrap();
    let r_stiff = alone(stiff).tight().unwrap().rate;
    let r_soft = alone(soft).tight().unwrap().rate;
    assert!(t.rate <= r_stiff.min(r_soft) * (1.0 + 1e-9), "{} vs {r_stiff}, {r_soft}", t.rate);
    assert!(t.rate >= 0.5 * r_stiff.min(r_soft));
}

/// theory.md §5.4: the adversary built from the tight P is (nearly) the worst case: the slowest
/// decay it achieves over several initial states is within 5% (Both) / 15% (Sum) of the
/// certified rate, and never faster than... never slower than certified.
#[test]
fn adversarial_decay_is_within_5_percent_both_and_15_percent_sum_of_certified_rate() {
    let arm = Arm::paper(1).unwrap();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0)];
    for (bound, tol) in
        [(UncertaintyBound::both(1.0, 0.3).unwrap(), 0.05), (UncertaintyBound::sum(1.0, 0.3).unwrap(), 0.15)]
    {
        let cert = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap().tight().unwrap();
        let adv = Adversary::new(&cert, &arm, &target).unwrap();
        let mut slowest = f64::INFINITY;
        for (e0, de0) in [(0.1, 0.0), (0.0, 1.0), (0.1, -1.0), (-0.05, 0.7), (0.1, 0.1)] {
            let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
            let init =
                ArmState::new(&[target[0] + Vector2::new(e0, 0.3 * e0)], &[Vector2::new(de0, -0.5 * de0)]).unwrap();
            let traj = Simulation::new(&arm, &adv, &mut pd)
                .integrator(ExplicitRk::dopri5(1e-11, 1e-16).unwrap())
                .time_span(0.0, 3.0)
                .output_interval(0.05)
                .initial_state(init)
                .run()
                .unwrap()
                .completed()
                .unwrap();
            let env = cert.envelope(&traj, &target).unwrap();
            assert!(env.holds(1e-6), "{bound:?}: ratio {}", env.worst_ratio);
            // Asymptotic V-decay rate over [1, 3] s.
            let (k1, k2) = (20, traj.len() - 1);
            let measured = -(env.values[k2] / env.values[k1]).ln() / (traj.times()[k2] - traj.times()[k1]);
            slowest = slowest.min(measured);
        }
        assert!(slowest >= cert.rate * (1.0 - 1e-6), "{bound:?}: {slowest} < {}", cert.rate);
        assert!(
            slowest <= cert.rate * (1.0 + tol),
            "{bound:?}: adversary decays at {slowest}, certified {}",
            cert.rate
        );
        eprintln!("{:?}: certified V-rate {:.5}, slowest adversarial {:.5}", bound.class(), cert.rate, slowest);
    }
}

/// Optimality against an independent code path: with the general Boyd–Balakrishnan H∞
/// routine (faer eigenvalues, no closed form), the certified σ passes for the returned
/// multiplier, while 0.5% more fails for every multiplier on a dense grid.
#[test]
fn tight_sigma_is_optimal_over_dense_multiplier_grid_by_independent_hamiltonian_hinf() {
    let s = Segment::default();
    let a0 = (s.effective_stiffness() + s.input_gain() * 20.0) / s.inertia_density();
    let a1 = (s.damping() + s.input_gain() * 8.0) / s.inertia_density();
    let b2 = 2.0 / (s.length() * s.inertia_density());
    let peak = |q1: f64, q2: f64, sigma: f64| {
        let a = vec![vec![sigma, 1.0], vec![-a0, sigma - a1]];
        let c = vec![vec![q1.sqrt(), 0.0], vec![0.0, q2.sqrt()]];
        hinf_norm(&a, &[0.0, b2], &c, 1e-10).unwrap()
    };
    for bound in [UncertaintyBound::both(1.0, 0.3).unwrap(), UncertaintyBound::sum(1.0, 0.3).unwrap()] {
        let t = sanity(bound).tight().unwrap();
        let sigma = t.state_rate();
        let q = |m: f64| match bound.class() {
            UncertaintyClass::Both => (m, (1.0 - m) * 0.09),
            _ => (1.0 / m, 0.09 / (1.0 - m)),
        };
        let q_cert = match t.multiplier.unwrap() {
            Multiplier::Theta(th) => q(th),
            Multiplier::Rho(r) => q(1.0 / (1.0 + r)),
        };
        assert!(peak(q_cert.0, q_cert.1, sigma) < 1.0);
        for k in 0..=400 {
            let m = match bound.class() {
                UncertaintyClass::Both => k as f64 / 400.0,
                _ => (k as f64 + 0.5) / 401.0,
            };
            let (q1, q2) = q(m);
            assert!(peak(q1, q2, 1.005 * sigma) >= 1.0, "{bound:?}: m = {m} certifies 1.005 σ");
        }
    }
}

/// A long non-uniform arm (20 distinct segments): all three checks stay fast, and the sound
/// ones certify with one P per segment.
#[test]
fn twenty_distinct_segments_are_certified_quickly() {
    let segs: Vec<Segment> = (0..20)
        .map(|i| {
            let f = 1.0 + 0.05 * i as f64;
            Segment::new(SegmentParams { stiffness: 2.0 * f, inertia_density: 0.05 / f, ..SegmentParams::default() })
                .unwrap()
        })
        .collect();
    let arm = Arm::new(segs).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(0.5, 0.2).unwrap()).unwrap();
    let start = std::time::Instant::now();
    let [printed, corrected, tight] = c.all().unwrap();
    let elapsed = start.elapsed();
    assert!(printed.certified && corrected.is_guarantee() && tight.is_guarantee());
    assert_eq!(tight.lyapunov.len(), 20);
    assert!(tight.rate > corrected.rate);
    assert!(elapsed.as_secs_f64() < 5.0, "{elapsed:?}");
}

// ---------------------------------------------------------------------------------------
// Regression tests for the verification of returned certificates (scale-invariant check,
// per-segment regularisation, extreme η). The references below are independent of
// `tight.rs`: nalgebra generalized eigenvalues, a seeded random-search falsifier of
// `(V̇ + rate·V)/V ≤ 0` under the worst admissible `w`, and simulated envelopes.

/// `(a0, a1, b2)` of every segment, from the segment parameters (eq. 12).
fn loop_coeffs(arm: &Arm, k1: f64, k2: f64) -> Vec<(f64, f64, f64)> {
    arm.segments()
        .iter()
        .map(|s| {
            let a0 = (s.effective_stiffness() + s.input_gain() * k1) / s.inertia_density();
            let a1 = (s.damping() + s.input_gain() * k2) / s.inertia_density();
            (a0, a1, 2.0 / (s.length() * s.inertia_density()))
        })
        .collect()
}

/// Zero bound (`w ≡ 0`): `max_x (V̇_i + rate·V_i)/V_i` per segment, exactly, as the largest
/// generalized eigenvalue of `(PA + AᵀP + rate·P, P)` (nalgebra Cholesky).
fn nominal_ratio_per_segment(cert: &Certificate, arm: &Arm) -> Vec<f64> {
    use nalgebra::Matrix2;
    loop_coeffs(arm, cert.k1, cert.k2)
        .iter()
        .zip(&cert.lyapunov)
        .map(|(&(a0, a1, _), p)| {
            let a = Matrix2::new(0.0, 1.0, -a0, -a1);
            let pm = Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1]);
            let nm = pm * a + a.transpose() * pm + pm * cert.rate;
            let Some(ch) = pm.cholesky() else { return f64::INFINITY };
            let li = ch.l().try_inverse().unwrap();
            (li * nm * li.transpose()).symmetric_eigenvalues().max()
        })
        .collect()
}

/// `(V̇ + rate·V)/V` at the stacked error `x = (e_k, ė_k)_k` under the worst admissible `w`
/// (theory.md §5.4: along `(Bᵀ P x_k)_k` with the largest magnitude the class allows).
fn worst_w_ratio(cert: &Certificate, lp: &[(f64, f64, f64)], x: &[f64]) -> f64 {
    let (mut f, mut v, mut vv, mut e2, mut de2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..2 * lp.len() {
        let (a0, a1, b2) = lp[k / 2];
        let p = cert.lyapunov[k / 2];
        let (e, de) = (x[2 * k], x[2 * k + 1]);
        let px = [p[0][0] * e + p[0][1] * de, p[1][0] * e + p[1][1] * de];
        let vk = e * px[0] + de * px[1];
        f += 2.0 * (px[0] * de + px[1] * (-a0 * e - a1 * de)) + cert.rate * vk;
        v += vk;
        vv += (b2 * px[1]).powi(2);
        e2 += e * e;
        de2 += de * de;
    }
    f += 2.0 * vv.sqrt() * cert.bound.max_magnitude(e2.sqrt(), de2.sqrt());
    f / v
}

/// Seeded random search with coordinate hill-climbing for the largest [`worst_w_ratio`].
fn falsify(cert: &Certificate, arm: &Arm, seed: u64, tries: usize) -> f64 {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let lp = loop_coeffs(arm, cert.k1, cert.k2);
    let d = 4 * lp.len();
    let mut best = f64::NEG_INFINITY;
    for _ in 0..tries {
        let mut x: Vec<f64> = (0..d).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
        let s = 10f64.powf(rng.random::<f64>() * 6.0 - 3.0);
        for k in 0..d / 2 {
            x[2 * k + 1] *= s;
        }
        if rng.random_bool(0.3) {
            // Concentrate on one segment: the others' V may hide a growing one.
            let keep = rng.random_range(0..lp.len());
            for (k, xi) in x.iter_mut().enumerate() {
                if k / 4 != keep {
                    *xi *= 1e-6;
                }
            }
        }
        let mut fx = worst_w_ratio(cert, &lp, &x);
        let mut step = 0.3;
        for _ in 0..300 {
            let i = rng.random_range(0..d);
            let scale = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let dlt = (rng.random::<f64>() * 2.0 - 1.0) * step * scale;
            x[i] += dlt;
            let fy = worst_w_ratio(cert, &lp, &x);
            if fy > fx {
                fx = fy;
            } else {
                x[i] -= dlt;
                step *= 0.99;
            }
        }
        best = best.max(fx);
    }
    best
}

/// Worst envelope ratio of a NoH run from `start` (tight dopri5).
fn nominal_envelope(cert: &Certificate, arm: &Arm, start: &[Vector2<f64>], t_end: f64) -> f64 {
    let n = arm.n_segments();
    let target = vec![Vector2::new(0.0, 0.0); n];
    let mut pd = PdFeedforward::linear(arm, cert.k1, cert.k2, &target).unwrap();
    let init = ArmState::new(start, &vec![Vector2::new(0.0, 0.0); n]).unwrap();
    let run = Simulation::new(arm, &NoH, &mut pd)
        .integrator(ExplicitRk::dopri5(1e-11, 1e-15).unwrap())
        .time_span(0.0, t_end)
        .output_interval(0.002)
        .initial_state(init)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    cert.envelope(&run, &target).unwrap().worst_ratio
}

fn repro_arm() -> Arm {
    let p = |inertia_density, damping, elastic, stiffness, length| SegmentParams {
        inertia_density,
        damping,
        elastic,
        stiffness,
        length,
    };
    Arm::new(vec![
        Segment::new(p(0.013, 2.0, 1.6, 2.5, 1.2)).unwrap(),
        Segment::new(p(0.46, 0.0, 0.28, 4.5, 0.2)).unwrap(),
    ])
    .unwrap()
}

/// Reviewer's repro 1: a non-uniform arm with `h ≡ 0`. The old check (absolute 1e-10, one
/// regularisation for all segments) certified 0.00974 while segment 0's V grew at ~16 /s.
#[test]
fn zero_bound_non_uniform_arm_certificate_is_true_for_every_segment() {
    let arm = repro_arm();
    let c = Certifier::new(&arm, 17.0, 0.4, &NoH).unwrap();
    let t = c.tight().unwrap();
    assert!(t.is_guarantee(), "{:?}", t.failure);
    for (i, r) in nominal_ratio_per_segment(&t, &arm).iter().enumerate() {
        assert!(*r <= 0.0, "segment {i}: max (V̇ + rate V)/V = {r} > 0 (rate {})", t.rate);
    }
    // Tight: a zero bound certifies (almost) twice the nominal decay.
    assert!(t.rate >= 0.99 * 2.0 * c.nominal_decay(), "{} vs {}", t.rate, 2.0 * c.nominal_decay());
    // Segment 0 off target, segment 1 at rest: the old certificate failed this (ratio 1.09).
    let ratio = nominal_envelope(&t, &arm, &[Vector2::new(0.1, 0.0), Vector2::new(0.0, 0.0)], 2.0);
    assert!(ratio <= 1.0 + 1e-6, "envelope ratio {ratio}");
}

/// Reviewer's repro 2: the paper's arm at k1 = 20, k2 = 8 with a zero bound (the fig5
/// scenario). The old certificate (rate 8.235290) had λmax(LMI) = +2e-15 and
/// max (V̇ + rV)/V = +0.00097.
#[test]
fn zero_bound_paper_arm_certificate_is_true_and_tight() {
    let arm = Arm::paper(2).unwrap();
    let c = sanity(UncertaintyBound::zero());
    let t = c.tight().unwrap();
    assert!(t.is_guarantee());
    for r in nominal_ratio_per_segment(&t, &arm) {
        assert!(r <= 0.0, "max (V̇ + rate V)/V = {r} > 0 (rate {})", t.rate);
    }
    assert!(t.rate >= 0.999 * 2.0 * c.nominal_decay());
    for start in [[0.1, 0.0], [0.0, 0.1], [0.1, -0.05]] {
        let s = Vector2::new(start[0], start[1]);
        let ratio = nominal_envelope(&t, &arm, &[s, s], 1.5);
        assert!(ratio <= 1.0 + 1e-7, "start {start:?}: envelope ratio {ratio}");
    }
}

/// Tiny non-zero bounds (the regularisation used to be relative to `q ≈ 1e-13`, so `P`
/// was rounding noise): no direction may violate the claimed rate.
#[test]
fn tiny_bounds_on_non_uniform_arms_certify_only_true_rates() {
    let stiff = Segment::new(SegmentParams { stiffness: 4.0, damping: 0.8, ..SegmentParams::default() }).unwrap();
    let soft = Segment::new(SegmentParams { stiffness: 1.0, length: 0.7, ..SegmentParams::default() }).unwrap();
    let arms = [(Arm::new(vec![stiff, soft]).unwrap(), 20.0, 8.0), (repro_arm(), 17.0, 0.4)];
    for (arm, k1, k2) in &arms {
        for bound in [
            UncertaintyBound::sum(2.85e-7, 0.0).unwrap(),
            UncertaintyBound::sum(0.0, 2.85e-7).unwrap(),
            UncertaintyBound::both(1e-7, 3e-8).unwrap(),
            UncertaintyBound::sum(1e-5, 1e-6).unwrap(),
        ] {
            let t = Certifier::with_bound(arm, *k1, *k2, bound).unwrap().tight().unwrap();
            assert!(t.is_guarantee(), "{bound:?}: {:?}", t.failure);
            let worst = falsify(&t, arm, 7, 12);
            assert!(worst <= 1e-9 * t.rate, "{bound:?}: max (V̇ + rate V)/V = {worst} (rate {})", t.rate);
        }
    }
}

/// Seeded random plants, gains and bounds (the reviewer's falsifier, smaller): every
/// returned tight certificate survives the worst-w random search.
#[test]
fn random_plants_tight_certificates_survive_the_worst_w_falsifier() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20240611);
    let lu = |rng: &mut rand_chacha::ChaCha8Rng, lo: f64, hi: f64| 10f64.powf(lo + (hi - lo) * rng.random::<f64>());
    let mut certified = 0;
    for case in 0..40 {
        let n = rng.random_range(1..=3);
        let mk = |rng: &mut rand_chacha::ChaCha8Rng| {
            Segment::new(SegmentParams {
                inertia_density: lu(rng, -2.0, 0.0),
                damping: if rng.random_bool(0.2) { 0.0 } else { lu(rng, -2.0, 0.5) },
                elastic: lu(rng, -1.0, 1.0),
                stiffness: lu(rng, -1.0, 0.7),
                length: lu(rng, -1.0, 0.3),
            })
            .unwrap()
        };
        let segs: Vec<Segment> = (0..n).map(|_| mk(&mut rng)).collect();
        let arm = Arm::new(segs).unwrap();
        let (k1, k2) = (lu(&mut rng, -1.0, 2.0), lu(&mut rng, -1.0, 2.0));
        let e1 = if rng.random_bool(0.15) { 0.0 } else { lu(&mut rng, -8.0, 1.0) };
        let e2 = if rng.random_bool(0.15) { 0.0 } else { lu(&mut rng, -8.0, 1.0) };
        let bound = if rng.random_bool(0.5) {
            UncertaintyBound::both(e1, e2).unwrap()
        } else {
            UncertaintyBound::sum(e1, e2).unwrap()
        };
        let t = Certifier::with_bound(&arm, k1, k2, bound).unwrap().tight().unwrap();
        assert!(!matches!(t.failure, Some(Failure::VerificationFailed { .. })), "case {case}: {:?}", t.failure);
        if !t.is_guarantee() {
            continue;
        }
        certified += 1;
        let worst = if bound.is_zero() {
            nominal_ratio_per_segment(&t, &arm).into_iter().fold(f64::NEG_INFINITY, f64::max)
        } else {
            falsify(&t, &arm, case, 6)
        };
        assert!(worst <= 1e-9 * t.rate, "case {case} {bound:?}: max (V̇ + rate V)/V = {worst} (rate {})", t.rate);
    }
    assert!(certified >= 15, "only {certified} certified");
}

/// Huge η: η² used to overflow, the NaN peak was dropped by `fold(0.0, f64::max)`, and the
/// result was `VerificationFailed{NaN}` with `max_uncertainty_scale() = Some(inf)`. The
/// reference is homogeneity: `max_scale(λ·η) = max_scale(η)/λ`.
#[test]
fn huge_bounds_report_uncertainty_too_large_with_a_finite_homogeneous_scale() {
    for class in [UncertaintyClass::Both, UncertaintyClass::Sum] {
        let unit = sanity(UncertaintyBound::new(class, 1.0, 0.3).unwrap()).max_uncertainty_scale().unwrap();
        for eta in [1e154, 1e155, 1e200, 1e300, f64::MAX] {
            let c = sanity(UncertaintyBound::new(class, eta, 0.3 * eta).unwrap());
            let t = c.tight().unwrap();
            assert!(!t.certified, "{class:?} {eta:e}");
            let Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(s) }) = t.failure else {
                panic!("{class:?} {eta:e}: expected UncertaintyTooLarge, got {:?}", t.failure);
            };
            assert!(s.is_finite() && s < 1.0, "{class:?} {eta:e}: {s}");
            let m = c.max_uncertainty_scale().unwrap();
            assert!(m.is_finite() && (m - s).abs() <= 1e-12 * s, "{m} vs {s}");
            let expect = unit / eta;
            assert!((s - expect).abs() <= 1e-6 * expect, "{class:?} {eta:e}: {s} vs {expect}");
            if s * eta > 1e-200 {
                let scaled = |f: f64| UncertaintyBound::new(class, f * s * eta, f * s * 0.3 * eta).unwrap();
                assert!(c.rebound(scaled(0.999)).tight().unwrap().is_guarantee(), "{class:?} {eta:e}");
            }
        }
    }
}

/// Tiny η: 1e-100 and 1e-160 used to give `VerificationFailed` while 1e-200 certified. All
/// must certify (nearly) the zero-bound rate, and the rate must be true.
#[test]
fn tiny_bounds_certify_nearly_the_nominal_rate() {
    let arm = Arm::paper(2).unwrap();
    let zero = sanity(UncertaintyBound::zero()).nominal_decay();
    for class in [UncertaintyClass::Both, UncertaintyClass::Sum] {
        for eta in [1e-12, 1e-100, 1e-160, 1e-200, 1e-300, 5e-324] {
            let c = sanity(UncertaintyBound::new(class, eta, eta).unwrap());
            let t = c.tight().unwrap();
            assert!(t.is_guarantee(), "{class:?} {eta:e}: {:?}", t.failure);
            assert!(t.rate >= 0.999 * 2.0 * zero, "{class:?} {eta:e}: {}", t.rate);
            assert!(t.lyapunov.iter().flatten().flatten().all(|v| v.is_finite()));
            let worst = falsify(&t, &arm, 3, 6);
            assert!(worst <= 1e-9 * t.rate, "{class:?} {eta:e}: {worst}");
        }
    }
}
