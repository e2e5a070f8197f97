//! The sampled-data certificate (zero-order hold) against an independent one-period map
//! (fine RK4 integration of the held loop, not a matrix exponential) and against
//! simulations of the sampled loop under adversarial and random admissible h.

use crate::common::{held_loop_phi, spectral_radius};
use flexarm::model::RandomAdmissible;
use flexarm::prelude::*;
use flexarm::stability::{Certificate, PlantCoefficients, SampledCertificate, SampledVerdict, certify_sampled};

fn plant(arm: &Arm) -> Vec<PlantCoefficients> {
    arm.segments().iter().map(PlantCoefficients::of).collect()
}

/// `Φ_T` of one default segment with PD gains `k`, by 20 000 classical RK4 steps of the
/// held loop ([`held_loop_phi`]).
pub(crate) fn independent_phi(seg: &Segment, k1: f64, k2: f64, t: f64) -> [[f64; 2]; 2] {
    held_loop_phi(&PlantCoefficients::of(seg), k1, k2, t, 20_000)
}

fn certified(arm: &Arm, bound: &UncertaintyBound, d: f64, t: f64) -> SampledCertificate {
    match certify_sampled(&plant(arm), 20.0, 8.0, bound, d, t).unwrap() {
        SampledVerdict::Certified(c) => c,
        SampledVerdict::Refused { reason, .. } => panic!("{bound:?} T = {t}: refused: {reason}"),
    }
}

#[test]
fn certified_rates_never_exceed_minus_two_ln_rho_over_t_from_an_independent_phi() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    let cases = [
        (UncertaintyBound::zero(), 0.002),
        (UncertaintyBound::zero(), 0.01),
        (UncertaintyBound::zero(), 0.03),
        (UncertaintyBound::zero(), 0.05),
        (UncertaintyBound::sum(0.15, 0.1).unwrap(), 0.002),
        (UncertaintyBound::sum(0.15, 0.1).unwrap(), 0.01),
        (UncertaintyBound::both(1.0, 0.3).unwrap(), 0.002),
    ];
    for (bound, t) in cases {
        let rho = spectral_radius(&independent_phi(&seg, 20.0, 8.0, t));
        let limit = -2.0 * rho.ln() / t;
        let c = certified(&arm, &bound, 0.0, t);
        assert!(c.rate > 0.0 && c.rate <= limit * (1.0 + 1e-9), "{bound:?} T = {t}: rate {} > limit {limit}", c.rate);
        assert!((c.spectral_radius - rho).abs() < 1e-9, "T = {t}: ρ {} vs independent {rho}", c.spectral_radius);
        assert!(c.gain >= 1.0 && c.v_inf == 0.0);
        if bound.is_zero() {
            // Without uncertainty the certificate reaches the limit.
            assert!(c.rate >= limit * (1.0 - 1e-6), "T = {t}: rate {} well below {limit}", c.rate);
        }
    }
}

#[test]
fn refuses_where_the_independent_rho_is_at_least_one() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    for t in [0.063, 0.08, 0.2] {
        let rho = spectral_radius(&independent_phi(&seg, 20.0, 8.0, t));
        assert!(rho >= 1.0, "T = {t}: independent ρ = {rho}");
        match certify_sampled(&plant(&arm), 20.0, 8.0, &UncertaintyBound::zero(), 0.0, t).unwrap() {
            SampledVerdict::Refused { reason, spectral_radius } => {
                assert!(reason.starts_with(&format!("sampled loop unstable at T = {t} s (ρ = ")), "{reason}");
                assert!((spectral_radius - rho).abs() < 1e-9 * rho);
            }
            SampledVerdict::Certified(c) => panic!("T = {t}: certified {c:?}"),
        }
    }
    // Just below the stability limit (≈ 62 ms) it still certifies, at a small rate.
    let rho = spectral_radius(&independent_phi(&seg, 20.0, 8.0, 0.062));
    assert!(rho < 1.0);
    let c = certified(&arm, &UncertaintyBound::zero(), 0.0, 0.062);
    assert!(c.rate <= -2.0 * rho.ln() / 0.062 * (1.0 + 1e-9));
}

#[test]
fn platform_certifies_at_most_its_true_sampled_v_rate() {
    let scenario = PaperScenario::platform().unwrap();
    let c = certified(scenario.arm(), &UncertaintyBound::zero(), 0.0, 0.002);
    // The sampled V-rate is 8.224, the continuous one 8.235.
    assert!(c.rate <= 8.2237 && c.rate > 8.2236, "rate {}", c.rate);
    let continuous =
        Certifier::with_bound(scenario.arm(), 20.0, 8.0, UncertaintyBound::zero()).unwrap().tight().unwrap();
    assert!(continuous.rate > 8.23 && c.rate < continuous.rate);
}

#[test]
fn invalid_inputs_name_the_field() {
    let arm = Arm::paper(1).unwrap();
    let mut p = plant(&arm);
    let b = UncertaintyBound::zero();
    for (t, field) in [(0.0, "period"), (f64::NAN, "period")] {
        let e = certify_sampled(&p, 20.0, 8.0, &b, 0.0, t).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let e = certify_sampled(&p, 20.0, 8.0, &b, -1.0, 0.01).unwrap_err();
    assert!(e.to_string().contains("offset_bound"), "{e}");
    p[0].inertia_density = 0.0;
    let e = certify_sampled(&p, 20.0, 8.0, &b, 0.0, 0.01).unwrap_err();
    assert!(e.to_string().contains("plant[0].inertia_density"), "{e}");
    assert!(certify_sampled(&[], 20.0, 8.0, &b, 0.0, 0.01).is_err());
}

/// A constant offset `h ≡ d` (per component), on top of another model.
struct Offset<H> {
    inner: H,
    d: Vec<f64>,
}

impl<H: HModel> HModel for Offset<H> {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        self.inner.accumulate(arm, kappa, dkappa, h);
        for (hk, dk) in h.iter_mut().zip(&self.d) {
            *hk += dk;
        }
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        self.inner.bound(arm)
    }
}

/// The tight certificate's structure carrying the sampled `P`, so that
/// [`Adversary`](flexarm::stability::Adversary) pushes `V̇` up for that `P`.
fn as_certificate(arm: &Arm, c: &SampledCertificate, bound: UncertaintyBound) -> Certificate {
    let mut cert = Certifier::with_bound(arm, 20.0, 8.0, UncertaintyBound::zero()).unwrap().tight().unwrap();
    cert.lyapunov = c.p.iter().map(|p| p[0]).collect();
    cert.bound = bound;
    cert
}

fn v_of(c: &SampledCertificate, y: &[f64], target: &[f64]) -> f64 {
    let n2 = target.len();
    (0..n2)
        .map(|k| {
            let p = &c.p[k / 2][k % 2];
            let (e, de) = (y[k] - target[k], y[n2 + k]);
            p[0][0] * e * e + 2.0 * p[0][1] * e * de + p[1][1] * de * de
        })
        .sum()
}

/// Runs the sampled loop and returns the worst `V(t) / (gain e^{−rate t} V(0) + v_inf)`.
fn worst_ratio(arm: &Arm, h: &dyn HModel, c: &SampledCertificate, start: &ArmState, t_end: f64) -> f64 {
    let target = vec![Vector2::new(-PI / 14.0, -PI / 24.0); arm.n_segments()];
    let flat: Vec<f64> = target.iter().flat_map(|v| [v.x, v.y]).collect();
    let law = PdFeedforward::linear(arm, 20.0, 8.0, &target).unwrap();
    let mut sampled = Sampled::new(law, c.period).unwrap();
    let run = Simulation::new(arm, h, &mut sampled)
        .time_span(0.0, t_end)
        .output_interval(c.period / 4.0)
        .initial_state(start.clone())
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let v0 = v_of(c, run.state(0), &flat);
    (0..run.len())
        .map(|k| {
            let t = run.times()[k];
            v_of(c, run.state(k), &flat) / (c.gain * (-c.rate * t).exp() * v0 + c.v_inf)
        })
        .fold(0.0, f64::max)
}

fn starts(n: usize) -> Vec<ArmState> {
    let kd = Vector2::new(-PI / 14.0, -PI / 24.0);
    vec![
        ArmState::at_rest(n),
        ArmState::new(&vec![kd + Vector2::new(0.3, -0.2); n], &vec![Vector2::new(-2.0, 3.0); n]).unwrap(),
        ArmState::new(&vec![kd; n], &vec![Vector2::new(5.0, -1.0); n]).unwrap(),
        ArmState::new(&vec![kd + Vector2::new(-0.5, 0.1); n], &vec![Vector2::new(0.0, 0.0); n]).unwrap(),
    ]
}

#[test]
fn nominal_sampled_runs_stay_under_the_bound_at_every_output_sample() {
    let arm = Arm::paper(2).unwrap();
    for t in [0.002, 0.01, 0.03, 0.05, 0.062] {
        let c = certified(&arm, &UncertaintyBound::zero(), 0.0, t);
        for s in starts(2) {
            let w = worst_ratio(&arm, &NoH, &c, &s, 3.0);
            assert!(w <= 1.0 + 1e-6, "T = {t}: V/bound = {w}");
        }
    }
}

#[test]
fn uncertain_sampled_runs_under_adversarial_and_random_h_stay_under_the_bound() {
    let arm = Arm::paper(2).unwrap();
    let target = vec![Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    for (bound, t) in [
        (UncertaintyBound::sum(0.15, 0.1).unwrap(), 0.002),
        (UncertaintyBound::sum(0.15, 0.1).unwrap(), 0.01),
        (UncertaintyBound::both(1.0, 0.3).unwrap(), 0.002),
    ] {
        let c = certified(&arm, &bound, 0.0, t);
        let adversary = flexarm::stability::Adversary::new(&as_certificate(&arm, &c, bound), &arm, &target).unwrap();
        for s in starts(2) {
            let w = worst_ratio(&arm, &adversary, &c, &s, 2.0);
            assert!(w <= 1.0 + 1e-6, "{bound:?} T = {t}, adversary: V/bound = {w}");
            for seed in 0..3 {
                let random = RandomAdmissible::new(bound, &target, seed).unwrap();
                let w = worst_ratio(&arm, &random, &c, &s, 2.0);
                assert!(w <= 1.0 + 1e-6, "{bound:?} T = {t}, seed {seed}: V/bound = {w}");
            }
        }
    }
}

#[test]
fn offset_runs_stay_under_the_bound_with_v_inf() {
    let arm = Arm::paper(2).unwrap();
    let target = vec![Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    let d_bar = 0.1;
    // Unit direction spread over the four components, norm d̄.
    let d: Vec<f64> = [0.5, -0.5, 0.5, 0.5].iter().map(|v| v * d_bar).collect();
    for (bound, t) in [(UncertaintyBound::zero(), 0.01), (UncertaintyBound::sum(0.15, 0.1).unwrap(), 0.002)] {
        let c = certified(&arm, &bound, d_bar, t);
        assert!(c.v_inf > 0.0);
        for s in starts(2) {
            for seed in 0..2 {
                let h = Offset { inner: RandomAdmissible::new(bound, &target, seed).unwrap(), d: d.clone() };
                let w = worst_ratio(&arm, &h, &c, &s, 2.0);
                assert!(w <= 1.0 + 1e-6, "{bound:?} T = {t}, seed {seed}: V/bound = {w}");
            }
        }
        // The offset is felt: the run settles at a positive V, which v_inf covers.
        let h = Offset { inner: NoH, d: d.clone() };
        assert!(worst_ratio(&arm, &h, &c, &ArmState::at_rest(2), 4.0) <= 1.0 + 1e-6);
    }
}

/// An unstable open loop (`EI* = −49`, `I_p = 0.01`: λ = 70 /s) held for up to 0.5 s, with
/// gains placing the exact sampled poles at 0.3 and 0.5 (rounded to `f64`). `Φ_T` is then
/// the difference of terms of size `e^{λT}` ≈ 10¹⁵: the spectral radii computed with
/// 80-digit arithmetic (mpmath, for these very `f64` gains) are the reference. A
/// certificate must be computed from a `Φ_T` that rounding has not decided: either its `ρ`
/// agrees with the exact one and its rate stays below `−2 ln ρ/T`, or it is refused.
#[test]
fn an_ill_conditioned_one_period_map_is_refused_not_certified_by_rounding() {
    let plant = [PlantCoefficients {
        inertia_density: 0.01,
        damping: 0.0,
        effective_stiffness: -49.0,
        input_gain: 1.0,
        length: 1.0,
    }];
    // (T, k1, k2, exact ρ) from the independent 80-digit computation.
    let cases: [(f64, f64, f64, f64); 7] = [
        (0.07142857142857142, 49.11712888989529, 0.7002994016394489, 0.5000000000000464),
        (0.14285714285714285, 49.00077867949781, 0.70000159188316, 0.49999999999529937),
        (0.21428571428571427, 49.00000524622801, 0.7000000107067123, 0.5000000000479925),
        (0.2857142857142857, 49.00000003534878, 0.7000000000721404, 0.5000000294223738),
        (0.35714285714285715, 49.00000000023818, 0.7000000000004861, 0.49999029335192735),
        (0.42857142857142855, 49.000000000001606, 0.7000000000000033, 0.4993973016729321),
        (0.5, 49.000000000000014, 0.7000000000000001, 0.3930924802683209),
    ];
    let mut refused = 0;
    for (t, k1, k2, rho_exact) in cases {
        match certify_sampled(&plant, k1, k2, &UncertaintyBound::zero(), 0.0, t).unwrap() {
            SampledVerdict::Certified(c) => {
                assert!(
                    (c.spectral_radius - rho_exact).abs() < 1e-6,
                    "T = {t}: ρ {} vs exact {rho_exact}",
                    c.spectral_radius
                );
                assert!(c.rate <= -2.0 * rho_exact.ln() / t * (1.0 + 1e-9), "T = {t}: rate {}", c.rate);
            }
            SampledVerdict::Refused { reason, .. } => {
                assert!(reason.contains("ill-conditioned") || reason.contains("uncertainty"), "T = {t}: {reason}");
                refused += 1;
            }
        }
    }
    // The longest holds (e^{70·0.5} ≈ 1.6·10¹⁵) cannot be computed in f64 at all.
    assert!(refused >= 2, "{refused}");
}
