//! The loop certificate against simulations of the configured loop: the bound
//! `V(t) ≤ gain·e^(−rate t)·V(0) + v_inf` is checked at every output sample, with `V`
//! computed here from the returned `center` and `p` (not by the certificate's own code),
//! under the configured h, the hardest admissible h for the returned `P`, and random
//! admissible h, from several initial states.
//!
//! The property tests run `FLEXARM_PROPTEST_CASES` cases per property (default 256).

use std::sync::atomic::{AtomicUsize, Ordering};

use flexarm::control::{Gains, LawDescription};
use flexarm::integrate::ExplicitRk;
use flexarm::prelude::*;
use flexarm::stability::{Assumption, LoopCertificate, LoopCertifier, LoopUncertainty};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// Relative allowance on the bound for integration error (dopri5, rtol 1e-10, atol 1e-13).
const TOL: f64 = 1e-6;

/// `V` at a flat state, from the certificate's `center` and `p`.
pub(crate) fn v_of(cert: &LoopCertificate, y: &[f64]) -> f64 {
    let n2 = y.len() / 2;
    let mut v = 0.0;
    for k in 0..n2 {
        let (i, c) = (k / 2, k % 2);
        let p = cert.p[i][c];
        let (e, de) = (y[k] - cert.center[i][c], y[n2 + k]);
        v += p[0][0] * e * e + (p[0][1] + p[1][0]) * e * de + p[1][1] * de * de;
    }
    v
}

/// The configured h plus a constant `d0` at the target, plus `inner` (zero at the target):
/// `h(κ, κ̇) = h_m(κ_d, 0) + d0 + inner(κ, κ̇)`, admissible for the bound `inner` obeys
/// around `κ_d` and `η0 ≥ ‖d0‖`.
pub(crate) struct Shifted<H> {
    at_target: Vec<f64>,
    inner: H,
}

impl<H: HModel> HModel for Shifted<H> {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        for (hk, v) in h.iter_mut().zip(&self.at_target) {
            *hk += v;
        }
        self.inner.accumulate(arm, kappa, dkappa, h);
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        self.inner.bound(arm)
    }
}

/// The hardest admissible `Δh` for the certificate's `P` around its center: `w = m·v/‖v‖`,
/// `v_k = B_iᵀ P_i z_k`, with the largest stacked magnitude the class allows for
/// `(κ − κ_d, κ̇)` (for a per-component class, `w_k = m_k·sign(v_k)` with each component's
/// largest magnitude); zero at the target.
pub(crate) struct Hardest {
    bound: UncertaintyBound,
    target: Vec<f64>,
    center: Vec<f64>,
    row: Vec<[f64; 2]>,
}

impl Hardest {
    pub(crate) fn new(cert: &LoopCertificate, arm: &Arm, target: &[f64]) -> Self {
        let row = (0..2 * arm.n_segments())
            .map(|k| {
                let s = arm.segments()[k / 2];
                let b2 = 2.0 / (s.length() * s.inertia_density());
                let p = cert.p[k / 2][k % 2];
                [b2 * p[1][0], b2 * p[1][1]]
            })
            .collect();
        let center = cert.center.iter().flat_map(|c| [c[0], c[1]]).collect();
        Hardest { bound: cert.bound, target: target.to_vec(), center, row }
    }
}

impl HModel for Hardest {
    fn accumulate(&self, _: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        let (mut e2, mut de2, mut v2) = (0.0, 0.0, 0.0);
        let v: Vec<f64> =
            (0..h.len()).map(|k| self.row[k][0] * (kappa[k] - self.center[k]) + self.row[k][1] * dkappa[k]).collect();
        for k in 0..h.len() {
            e2 += (kappa[k] - self.target[k]).powi(2);
            de2 += dkappa[k].powi(2);
            v2 += v[k] * v[k];
        }
        if self.bound.class().is_componentwise() {
            // Per component: the largest |w_k| the class allows, along sign(B_iᵀ P_i z_k).
            for k in 0..h.len() {
                h[k] += self.bound.component_max_magnitude(kappa[k] - self.target[k], dkappa[k]) * v[k].signum();
            }
            return;
        }
        let m = self.bound.max_magnitude(e2.sqrt(), de2.sqrt());
        if v2 > 0.0 && m > 0.0 {
            for k in 0..h.len() {
                h[k] += m * v[k] / v2.sqrt();
            }
        }
    }
    fn bound(&self, _: &Arm) -> UncertaintyBound {
        self.bound
    }
}

/// Worst `V(t)/(gain e^(−rate t) V(0) + v_inf)` over a run of `t_end` s.
pub(crate) fn worst_ratio(
    arm: &Arm,
    h: &dyn HModel,
    controller: &mut dyn Controller,
    cert: &LoopCertificate,
    start: &ArmState,
    t_end: f64,
) -> f64 {
    // A sampled loop is checked at every sample instant and three times between.
    let dt = controller.sample_period().map_or(0.01, |t| t / 4.0);
    let run = Simulation::new(arm, h, controller)
        .integrator(ExplicitRk::dopri5(1e-10, 1e-13).unwrap())
        .time_span(0.0, t_end)
        .output_interval(dt)
        .initial_state(start.clone())
        .run()
        .and_then(|r| r.completed())
        .expect("the run completes");
    let v0 = v_of(cert, run.state(0));
    let mut worst = 0.0f64;
    for k in 0..run.len() {
        let t = run.times()[k];
        let bound = cert.gain * (-cert.rate * t).exp() * v0 + cert.v_inf;
        let v = v_of(cert, run.state(k));
        worst = worst.max(v / (bound + 1e-300));
    }
    worst
}

fn flat(v: &[Vector2<f64>]) -> Vec<f64> {
    v.iter().flat_map(|x| [x.x, x.y]).collect()
}

/// Every admissible h the tests drive the loop with: the configured one, the hardest for
/// `P` with `d0` along `±` a fixed direction, and two random ones.
pub(crate) fn admissible(
    cert: &LoopCertificate,
    arm: &Arm,
    h_model: &dyn HModel,
    target: &[Vector2<f64>],
) -> Vec<Box<dyn HModel>> {
    let t = flat(target);
    let zeros = vec![0.0; t.len()];
    let base = h_model.eval(arm, &t, &zeros);
    let n2 = t.len();
    let unit: Vec<f64> = (0..n2).map(|k| if k % 3 == 0 { 1.0 } else { -0.5 }).collect();
    let un = unit.iter().map(|x| x * x).sum::<f64>().sqrt();
    let shifted = |sign: f64| -> Vec<f64> { (0..n2).map(|k| base[k] + sign * cert.eta0 * unit[k] / un).collect() };
    let mut hs: Vec<Box<dyn HModel>> = Vec::new();
    for sign in [1.0, -1.0] {
        hs.push(Box::new(Shifted { at_target: shifted(sign), inner: Hardest::new(cert, arm, &t) }));
    }
    for seed in [3, 11] {
        let r = RandomAdmissible::new(cert.bound, target, seed).unwrap();
        hs.push(Box::new(Shifted { at_target: shifted(1.0), inner: r }));
    }
    hs
}

/// Checks the bound under the configured h and every h of [`admissible`] from `starts`.
pub(crate) fn assert_bound_holds<C: Controller + Clone>(
    cert: &LoopCertificate,
    arm: &Arm,
    h_model: &dyn HModel,
    controller: &C,
    target: &[Vector2<f64>],
    starts: &[ArmState],
    t_end: f64,
) -> f64 {
    assert!(cert.certified, "{:?}", cert.reason);
    let mut worst = 0.0f64;
    for start in starts {
        if let Some(region) = cert.region {
            if v_of(cert, start.as_slice()) > region {
                continue;
            }
        }
        worst = worst.max(worst_ratio(arm, h_model, &mut controller.clone(), cert, start, t_end));
        for h in admissible(cert, arm, h_model, target) {
            worst = worst.max(worst_ratio(arm, &*h, &mut controller.clone(), cert, start, t_end));
        }
    }
    assert!(worst <= 1.0 + TOL, "V exceeded the certified bound: worst ratio {worst}");
    worst
}

fn fig5_target() -> Vec<Vector2<f64>> {
    vec![Vector2::new(-PI / 14.0, -PI / 24.0); 2]
}

pub(crate) fn starts(n: usize) -> Vec<ArmState> {
    vec![
        ArmState::at_rest(n),
        ArmState::new(&vec![Vector2::new(0.4, -0.3); n], &vec![Vector2::new(-1.0, 2.0); n]).unwrap(),
        ArmState::new(&vec![Vector2::new(-0.6, 0.1); n], &vec![Vector2::new(3.0, 0.0); n]).unwrap(),
    ]
}

#[test]
fn fig5_bench_certifies_around_its_offset_rest_point_and_its_runs_satisfy_the_bound() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let cert = LoopCertifier::new(&arm, &h, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(cert.certified, "{:?}", cert.reason);
    // The rest point, against a long simulation of the configured loop (independent).
    let run = Simulation::new(&arm, &h, &mut pd.clone()).time_span(0.0, 30.0).run().unwrap().completed().unwrap();
    let last = run.final_state().unwrap();
    for i in 0..2 {
        for c in 0..2 {
            assert!((cert.center[i][c] - last.kappa(i)[c]).abs() < 1e-8, "center {:?} vs run {:?}", cert.center, last);
        }
    }
    assert!((cert.center[0][0] - -0.2084).abs() < 1e-3 && (cert.center[0][1] - -0.1216).abs() < 1e-3);
    assert!(cert.v_inf > 0.0 && cert.gain >= 1.0 && cert.region.is_none());
    assert!(cert.applies_to_configured_loop && cert.violated.is_empty());
    let worst = assert_bound_holds(&cert, &arm, &h, &pd, &target, &starts(2), 6.0);
    eprintln!("fig5-bench: rate {} v_inf {} worst ratio {worst}", cert.rate, cert.v_inf);
}

#[test]
fn fig5_bench_tight_says_it_does_not_apply_because_the_feedforward_is_not_exact() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let [printed, corrected, tight] =
        LoopCertifier::new(&arm, &h, &pd, LoopUncertainty::model()).unwrap().idealised().unwrap();
    for c in [&printed, &corrected, &tight] {
        assert!(!c.applies_to_configured_loop);
        assert_eq!(c.violated, vec![Assumption::EXACT_FEEDFORWARD.to_owned()]);
    }
    assert!(tight.certified);
    // The exact feedforward of the same plant applies.
    let exact = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
    let [_, _, tight] = LoopCertifier::new(&arm, &h, &exact, LoopUncertainty::model()).unwrap().idealised().unwrap();
    assert!(tight.applies_to_configured_loop && tight.violated.is_empty());
}

#[test]
fn literal_pd_fig5_certifies_around_the_closed_form_offset_equilibrium() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    let pd = Pd::new(20.0, 8.0, &target).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(cert.certified, "{:?}", cert.reason);
    // κ_ss = c*k1 κ_d / (EI* + c*k1) = 4/7.8 κ_d.
    for i in 0..2 {
        for c in 0..2 {
            assert!((cert.center[i][c] - 4.0 / 7.8 * target[i][c]).abs() < 1e-12);
        }
    }
    // Only the rounding residual of the rest point is left as an offset.
    assert!(cert.offset < 1e-14 && cert.v_inf < 1e-24, "{} {}", cert.offset, cert.v_inf);
    assert_eq!(cert.margin, f64::INFINITY);
    // The nominal rate: 2·(slowest decay) of s² + a1 s + a0 (a0 = 156, a1 = 42) is the sup.
    let (a0, a1): (f64, f64) = (7.8 / 0.05, 2.1 / 0.05);
    let decay = (a1 - (a1 * a1 - 4.0 * a0).sqrt()) / 2.0;
    assert!(cert.rate <= 2.0 * decay && cert.rate > 0.99 * 2.0 * decay, "{} vs {}", cert.rate, 2.0 * decay);
    assert_bound_holds(&cert, &arm, &NoH, &pd, &target, &starts(2), 4.0);
    // With an offset bound η0 the floor appears, and the hardest h respects it.
    let u = LoopUncertainty::new(Some(UncertaintyBound::sum(0.2, 0.05).unwrap()), 0.05, 1.0).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &pd, u).unwrap().certify().unwrap();
    assert!(cert.v_inf > 0.0 && cert.gain == 2.0);
    assert!(!cert.applies_to_configured_loop || cert.violated.is_empty());
    assert_bound_holds(&cert, &arm, &NoH, &pd, &target, &starts(2), 4.0);
}

#[test]
fn model_feedforward_with_the_wrong_gravity_certifies_an_offset_its_runs_satisfy() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    let plant = Gravity::new(1.0).unwrap();
    let model = Gravity::new(0.5).unwrap();
    let pd = PdFeedforward::new(&arm, 20.0, 8.0, &target, &model).unwrap();
    let cert = LoopCertifier::new(&arm, &plant, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(cert.certified, "{:?}", cert.reason);
    let off = (cert.center[1][0] - target[1][0]).abs();
    assert!(off > 1e-3, "the wrong gravity moves the rest point ({off})");
    assert!(cert.v_inf > 0.0);
    assert_bound_holds(&cert, &arm, &plant, &pd, &target, &starts(2), 5.0);
    // "Does it survive 30% more gravity?": scale 1.3 and eta0 = 0.3·|h_g(κ_d)|.
    let zeros = vec![0.0; 4];
    let hg = plant.eval(&arm, &flat(&target), &zeros);
    let eta0 = 0.3 * hg.iter().map(|x| x * x).sum::<f64>().sqrt();
    let u = LoopUncertainty::new(None, eta0, 1.3).unwrap();
    let exact = PdFeedforward::new(&arm, 20.0, 8.0, &target, &plant).unwrap();
    let cert = LoopCertifier::new(&arm, &plant, &exact, u).unwrap().certify().unwrap();
    assert!(cert.certified, "{:?}", cert.reason);
    let stronger = Gravity::new(1.3).unwrap();
    assert!(worst_ratio(&arm, &stronger, &mut exact.clone(), &cert, &ArmState::at_rest(2), 5.0) <= 1.0 + TOL);
}

#[test]
fn a_target_that_needs_more_torque_than_the_limit_is_refused_with_the_number() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    let pd = Saturated::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap(), 3.0).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(!cert.certified);
    // τ_d = EI* κ_d / c* = 3.8·(π/14)/0.2.
    let need = 3.8 * PI / 14.0 / 0.2;
    assert_eq!(
        cert.reason.as_deref(),
        Some(format!("the rest point needs |tau_c| = {need:.3} > torque_limit 3").as_str())
    );
    assert_eq!(cert.margin, 0.0);
}

#[test]
fn torque_limited_fig5_certifies_a_sector_bound_its_saturated_runs_satisfy() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target();
    for (h, limit) in [(None, 6.0), (Some(SineViscous::new(-0.3, -0.1).unwrap()), 5.0)] {
        let law = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        let pd = Saturated::new(law, limit).unwrap();
        let hm: Box<dyn HModel> = match h {
            Some(h) => Box::new(h),
            None => Box::new(NoH),
        };
        let cert = LoopCertifier::new(&arm, &*hm, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
        assert!(cert.certified, "{:?}", cert.reason);
        // The unsaturated loop is one vertex of the sector: its nominal decay caps the rate.
        let nominal = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::zero()).unwrap().nominal_decay();
        assert!(cert.rate <= 2.0 * nominal, "{} > {}", cert.rate, 2.0 * nominal);
        let mut big = starts(2);
        big.push(ArmState::new(&[Vector2::new(3.0, -2.0); 2], &[Vector2::new(-20.0, 10.0); 2]).unwrap());
        let worst = assert_bound_holds(&cert, &arm, &*hm, &pd, &target, &big, 6.0);
        eprintln!("limit {limit}: rate {} region {:?} worst {worst}", cert.rate, cert.region);
    }
}

/// A law of the user's own: the certifier cannot see into it.
#[derive(Clone)]
struct Mine;

impl Controller for Mine {
    fn torque(&self, _: f64, kappa: &[f64], _: &[f64], _: &[f64], tau: &mut [f64]) {
        for (t, k) in tau.iter_mut().zip(kappa) {
            *t = -k;
        }
    }
}

#[test]
fn laws_the_certifier_cannot_see_into_and_sampled_saturated_loops_are_refused_with_the_reason() {
    let arm = Arm::paper(2).unwrap();
    assert!(matches!(Mine.describe(), LawDescription::Unsupported(_)));
    let cert = LoopCertifier::new(&arm, &NoH, &Mine, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(!cert.certified && cert.reason.as_deref().unwrap().starts_with("law not certifiable: a user Controller"));
    assert_eq!(cert.margin, 0.0);
    let boxed: Box<dyn Controller> = Box::new(Saturated::new(Mine, 2.0).unwrap());
    let cert = LoopCertifier::new(&arm, &NoH, &*boxed, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(!cert.certified && cert.reason.as_deref().unwrap().starts_with("law not certifiable"));
    // The platform rig's stateful sensor, filter and motor chain, even around a PD law.
    let target = fig5_target();
    let pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let rig = flexarm::platform::Rig::new(&arm, &pd, flexarm::platform::PlatformConfig::default()).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &rig, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(!cert.certified && cert.reason.as_deref().unwrap().starts_with("law not certifiable"), "{:?}", cert.reason);
    // A sampled and saturated loop: neither argument covers both.
    let both = Saturated::new(Sampled::new(pd.clone(), 0.002).unwrap(), 10.0).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &both, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(
        !cert.certified && cert.reason.as_deref().unwrap().starts_with("sampled loop with torque saturation"),
        "{:?}",
        cert.reason
    );
    assert_eq!(cert.margin, 0.0);
}

/// `Φ_T` by RK4 of the held loop (independent of the certifier's matrix exponentials).
use crate::common::spectral_radius;
use crate::stability_sampled::independent_phi;

#[test]
fn sampled_loops_certify_at_most_minus_two_ln_rho_over_t_and_their_runs_satisfy_the_bound() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    let target = fig5_target();
    let sine = SineViscous::new(-0.3, -0.1).unwrap();
    for t in [0.002, 0.01, 0.03, 0.05] {
        let limit = -2.0 * spectral_radius(&independent_phi(&seg, 20.0, 8.0, t)).ln() / t;
        // Nominal: the exact feedforward on h = 0. With an offset and a class: fig5-bench's
        // linear feedforward on SineViscous, around its offset rest point.
        let exact = Sampled::new(PdFeedforward::new(&arm, 20.0, 8.0, &target, &NoH).unwrap(), t).unwrap();
        let bench = Sampled::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap(), t).unwrap();
        let nominal = LoopCertifier::new(&arm, &NoH, &exact, LoopUncertainty::model()).unwrap().certify().unwrap();
        assert!(nominal.certified, "T = {t}: {:?}", nominal.reason);
        assert!(nominal.rate <= limit * (1.0 + 1e-9) && nominal.rate >= limit * (1.0 - 1e-6), "T = {t}");
        assert!(nominal.v_inf == 0.0 && nominal.region.is_none() && nominal.margin == f64::INFINITY);
        assert!(nominal.applies_to_configured_loop && nominal.assumes.iter().any(|a| a.contains("zero-order hold")));
        let w = assert_bound_holds(&nominal, &arm, &NoH, &exact, &target, &starts(2), 3.0);
        eprintln!(
            "T = {t}: limit {limit:.4}, nominal rate {:.4} (gain {:.4}), worst {w:.4}",
            nominal.rate, nominal.gain
        );
        let cert = LoopCertifier::new(&arm, &sine, &bench, LoopUncertainty::model()).unwrap().certify().unwrap();
        if !cert.certified {
            // Sound, not tight, at long periods: a refusal must name the sampled loop.
            assert!(cert.reason.as_deref().unwrap().starts_with("sampled loop"), "{:?}", cert.reason);
            eprintln!("T = {t}: fig5-bench sampled refused: {:?}", cert.reason);
            continue;
        }
        assert!(cert.rate <= limit * (1.0 + 1e-9) && cert.v_inf > 0.0 && cert.region.is_none(), "T = {t}");
        let w = assert_bound_holds(&cert, &arm, &sine, &bench, &target, &starts(2), 3.0);
        eprintln!(
            "T = {t}: fig5-bench sampled rate {:.4} gain {:.4} v_inf {:.3e} margin {:.4}, worst {w:.4}",
            cert.rate, cert.gain, cert.v_inf, cert.margin
        );
    }
    // The platform built-in: 2 ms hold on the three-segment arm.
    let prepared = flexarm::scenario::Scenario::built_in("platform").unwrap().prepare().unwrap();
    let cert = prepared.loop_certifier().unwrap().certify().unwrap();
    let last = prepared.arm.segments()[2];
    let limit = -2.0 * spectral_radius(&independent_phi(&last, 20.0, 8.0, 0.002)).ln() / 0.002;
    assert!(cert.certified && cert.applies_to_configured_loop, "{:?}", cert.reason);
    assert!(cert.rate <= limit * (1.0 + 1e-9) && limit < 8.2237 && limit > 8.2236, "{} vs {limit}", cert.rate);
}

#[test]
fn sampled_loops_are_refused_where_the_independent_rho_is_at_least_one() {
    let arm = Arm::paper(2).unwrap();
    let seg = arm.segments()[0];
    let target = fig5_target();
    for t in [0.063, 0.08] {
        let rho = spectral_radius(&independent_phi(&seg, 20.0, 8.0, t));
        assert!(rho >= 1.0, "T = {t}: independent ρ = {rho}");
        let law = Sampled::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap(), t).unwrap();
        let cert = LoopCertifier::new(&arm, &NoH, &law, LoopUncertainty::model()).unwrap().certify().unwrap();
        assert!(!cert.certified && cert.margin == 0.0);
        let reason = cert.reason.unwrap();
        let head = format!("sampled loop unstable at T = {t} s (ρ = ");
        let printed: f64 = reason.strip_prefix(&head).and_then(|r| r.strip_suffix(')')).unwrap().parse().unwrap();
        assert!((printed - rho).abs() < 1e-3, "{reason} vs independent ρ = {rho}");
    }
}

#[test]
fn margins_are_unbounded_for_a_zero_bound_and_exact_for_the_tight_check() {
    let arm = Arm::paper(2).unwrap();
    let c = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(1.0, 0.3).unwrap()).unwrap();
    let [printed, corrected, tight] = c.all().unwrap();
    assert!(tight.margin > 1.0 && corrected.margin > 1.0 && printed.margin >= 1.0);
    // Just below the tight margin it certifies, just above it does not.
    let at = |s: f64| c.rebound(UncertaintyBound::both(s, 0.3 * s).unwrap()).tight().unwrap().certified;
    assert!(at(tight.margin * (1.0 - 1e-6)) && !at(tight.margin * (1.0 + 1e-6)));
    // The corrected margin is a lower bound: its scale certifies.
    let cs = corrected.margin * (1.0 - 1e-9);
    assert!(c.rebound(UncertaintyBound::both(cs, 0.3 * cs).unwrap()).corrected().certified);
    let zero = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::zero()).unwrap();
    assert_eq!(zero.tight().unwrap().margin, f64::INFINITY);
    let json = serde_json::to_value(zero.tight().unwrap()).unwrap();
    assert_eq!(json["margin"], "unbounded");
}

pub(crate) fn cases() -> u32 {
    std::env::var("FLEXARM_PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256)
}

pub(crate) fn runner(seed: u8) -> TestRunner {
    let config = Config { cases: cases(), failure_persistence: None, max_shrink_iters: 20, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

#[derive(Debug, Clone)]
struct Case {
    segment: SegmentParams,
    n: usize,
    k1: f64,
    k2: f64,
    /// The q components' own `(k1, k2)` (per-component gains), in half of the cases.
    q_gains: Option<(f64, f64)>,
    literal: bool,
    a: f64,
    mu: f64,
    eta_scale: f64,
    eta0: f64,
    limit: Option<f64>,
    period: Option<f64>,
    target: Vec<[f64; 2]>,
    start: Vec<[f64; 4]>,
}

fn case() -> impl Strategy<Value = Case> {
    (
        (0.02f64..0.2, 0.05f64..1.0, 0.2f64..2.0, 0.5f64..5.0, 0.2f64..1.0),
        1usize..=2,
        (2.0f64..40.0, 0.5f64..12.0, any::<bool>(), prop::option::of((2.0f64..40.0, 0.5f64..12.0))),
        (-1.0f64..1.0, -0.3f64..0.3, 0.5f64..2.0, 0.0f64..0.3),
        prop::option::of(0.5f64..3.0),
        // Zero-order-hold periods from 5 to 80 ms (log-uniform), in half of the cases.
        prop::option::of((0.005f64.ln()..0.08f64.ln()).prop_map(f64::exp)),
        prop::collection::vec((-0.4f64..0.4, -0.4f64..0.4), 2),
        prop::collection::vec((-0.5f64..0.5, -0.5f64..0.5, -2.0f64..2.0, -2.0f64..2.0), 2),
    )
        .prop_map(
            |((ip, b, c, ei, l), n, (k1, k2, literal, q_gains), (a, mu, eta_scale, eta0), limit, period, t, s)| Case {
                segment: SegmentParams { inertia_density: ip, damping: b, elastic: c, stiffness: ei, length: l },
                n,
                k1,
                k2,
                q_gains,
                literal,
                a,
                mu,
                eta_scale,
                eta0,
                limit,
                period,
                target: t.into_iter().map(|(x, y)| [x, y]).take(n).collect(),
                start: s.into_iter().map(|(a, b, c, d)| [a, b, c, d]).take(n).collect(),
            },
        )
}

/// The configured law of a case: literal PD or linear feedforward (the feedforward of
/// `h = 0`), with the q components' own gains when the case has them, sampled if it has a
/// period, saturated if limited.
fn law_of(c: &Case, arm: &Arm, target: &[Vector2<f64>]) -> Box<dyn Controller> {
    let law: Box<dyn Controller> = match (c.q_gains, c.literal) {
        (None, true) => Box::new(Pd::new(c.k1, c.k2, target).unwrap()),
        (None, false) => Box::new(PdFeedforward::linear(arm, c.k1, c.k2, target).unwrap()),
        (Some((k1q, k2q)), literal) => {
            let n = arm.n_segments();
            let gains = Gains::per_component(&vec![[c.k1, k1q]; n], &vec![[c.k2, k2q]; n]).unwrap();
            if literal {
                Box::new(Pd::with_gains(gains, target).unwrap())
            } else {
                Box::new(PdFeedforward::with_gains(arm, gains, target, &NoH).unwrap())
            }
        }
    };
    let law: Box<dyn Controller> = match c.period {
        Some(t) => Box::new(Sampled::new(law, t).unwrap()),
        None => law,
    };
    match c.limit {
        Some(limit) => Box::new(Saturated::new(law, limit).unwrap()),
        None => law,
    }
}

#[test]
fn whenever_the_loop_certificate_certifies_the_simulated_configured_loop_satisfies_its_bound() {
    let certified = AtomicUsize::new(0);
    let sampled = AtomicUsize::new(0);
    let per_component = AtomicUsize::new(0);
    let worst = std::sync::Mutex::new(0.0f64);
    let clock = std::time::Instant::now();
    runner(10)
        .run(&case(), |c| {
            let Ok(seg) = Segment::new(c.segment) else { return Ok(()) };
            let arm = Arm::uniform(c.n, seg).unwrap();
            let target: Vec<Vector2<f64>> = c.target.iter().map(|t| Vector2::new(t[0], t[1])).collect();
            let h = SineViscous::new(c.a, c.mu).unwrap();
            let own = h.bound(&arm);
            let bound = UncertaintyBound::new(own.class(), own.eta1() * c.eta_scale, own.eta2() * c.eta_scale).unwrap();
            let u = LoopUncertainty::new(Some(bound), c.eta0, 1.0).unwrap();
            let kappa: Vec<Vector2<f64>> = c.start.iter().map(|s| Vector2::new(s[0], s[1])).collect();
            let dkappa: Vec<Vector2<f64>> = c.start.iter().map(|s| Vector2::new(s[2], s[3])).collect();
            let start = ArmState::new(&kappa, &dkappa).unwrap();
            let law = law_of(&c, &arm, &target);
            let certifier = LoopCertifier::new(&arm, &h, &*law, u).unwrap().initial_state(start.clone()).unwrap();
            let cert = certifier.certify().unwrap();
            // A bound scaled below the model's own does not cover the configured h: that is
            // no certificate of the configured run, but its numbers still claim the bound for
            // every admissible h, and those are driven below.
            let h_outside = cert.violated == [Assumption::H_IN_BOUND.to_owned()];
            if !(cert.certified || h_outside) || cert.region.is_some_and(|r| v_of(&cert, start.as_slice()) > r) {
                return Ok(());
            }
            certified.fetch_add(1, Ordering::Relaxed);
            if c.period.is_some() {
                sampled.fetch_add(1, Ordering::Relaxed);
            }
            if c.q_gains.is_some() {
                per_component.fetch_add(1, Ordering::Relaxed);
            }
            let mut hs = admissible(&cert, &arm, &h, &target);
            // The configured h is driven only when it lies inside the stated bound.
            if !h_outside {
                hs.push(Box::new(h));
            }
            for hh in &hs {
                let r = worst_ratio(&arm, &**hh, &mut *law_of(&c, &arm, &target), &cert, &start, 3.0);
                let mut w = worst.lock().unwrap();
                *w = w.max(r);
                if r.is_nan() || r > 1.0 + TOL {
                    return Err(TestCaseError::fail(format!("ratio {r} for {cert:?}")));
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "loop certificate: {} certified ({} sampled, {} with per-component gains) of {} cases in {:.1} s; worst V/bound {}",
        certified.load(Ordering::Relaxed),
        sampled.load(Ordering::Relaxed),
        per_component.load(Ordering::Relaxed),
        cases(),
        clock.elapsed().as_secs_f64(),
        worst.lock().unwrap()
    );
    assert!(certified.load(Ordering::Relaxed) > cases() as usize / 4);
    assert!(sampled.load(Ordering::Relaxed) > cases() as usize / 20, "too few sampled loops certified");
    assert!(per_component.load(Ordering::Relaxed) > cases() as usize / 16, "too few per-component loops certified");
}

#[test]
fn the_certify_report_carries_the_loop_object_and_every_check_its_scope_and_margin() {
    let prepared = flexarm::scenario::Scenario::built_in("fig5-bench").unwrap().prepare().unwrap();
    let lc = prepared.loop_certifier().unwrap();
    let looped = lc.certify().unwrap();
    let checks = lc.idealised().unwrap();
    let certifier = Certifier::with_bound(&prepared.arm, 20.0, 8.0, prepared.uncertainty).unwrap();
    let doc =
        serde_json::to_value(flexarm::report::CertifyReport::new(&certifier, &checks).with_loop(&looped)).unwrap();
    let l = &doc["loop"];
    for key in [
        "certified",
        "reason",
        "center",
        "p",
        "rate",
        "gain",
        "v_inf",
        "region",
        "assumes",
        "applies_to_configured_loop",
        "violated",
        "margin",
    ] {
        assert!(l.get(key).is_some(), "loop.{key} missing");
    }
    assert_eq!(l["certified"], true);
    assert_eq!(l["region"], serde_json::Value::Null);
    assert_eq!(l["p"][1][0].as_array().unwrap().len(), 2, "P_theta is 2x2");
    for check in ["printed", "corrected", "tight"] {
        for key in ["assumes", "applies_to_configured_loop", "violated", "margin"] {
            assert!(doc[check].get(key).is_some(), "{check}.{key} missing");
        }
    }
    assert_eq!(doc["tight"]["applies_to_configured_loop"], false);
    assert_eq!(doc["tight"]["violated"], serde_json::json!(["exact feedforward"]));
    assert_eq!(doc["tight"]["p_segments"].as_array().unwrap().len(), 2);
}

#[test]
fn uncertainty_eta0_and_scale_keys_scale_the_models_own_bound_and_incomplete_classes_name_the_key() {
    use flexarm::scenario::{Format, Scenario};
    let mut s = Scenario::built_in("fig5-bench").unwrap();
    let text = s.to_toml() + "\n[uncertainty]\neta0 = 0.02\nscale = 1.3\n";
    s = Scenario::parse(&text, Format::Toml).unwrap();
    let p = s.prepare().unwrap();
    // SineViscous(-0.3, -0.1) on l = 0.5: ComponentSum(0.15, 0.1), times 1.3.
    assert_eq!(p.uncertainty.class(), UncertaintyClass::ComponentSum);
    assert!((p.uncertainty.eta1() - 0.195).abs() < 1e-15 && (p.uncertainty.eta2() - 0.13).abs() < 1e-15);
    let c = p.loop_certifier().unwrap().certify().unwrap();
    assert!((c.eta0 - 0.026).abs() < 1e-15);
    // Scaled above the model's own bound, the configured h stays admissible.
    assert!(c.violated.is_empty(), "{:?}", c.violated);
    let bad = Scenario::built_in("fig5-bench").unwrap().to_toml() + "\n[uncertainty]\nclass = \"sum\"\neta1 = 0.1\n";
    let err = Scenario::parse(&bad, Format::Toml).unwrap().prepare().unwrap_err();
    assert_eq!(err.key, "uncertainty.eta2");
    let neg = Scenario::built_in("fig5-bench").unwrap().to_toml() + "\n[uncertainty]\nscale = -1.0\n";
    let err = Scenario::parse(&neg, Format::Toml).unwrap().prepare().unwrap_err();
    assert_eq!(err.key, "uncertainty.scale");
    // A smaller bound than the model's own: the configured h is not covered, so the
    // configured loop is not certified, and the reason says why.
    let small = Scenario::built_in("fig5-bench").unwrap().to_toml() + "\n[uncertainty]\nscale = 0.5\n";
    let c =
        Scenario::parse(&small, Format::Toml).unwrap().prepare().unwrap().loop_certifier().unwrap().certify().unwrap();
    assert!(!c.certified && !c.applies_to_configured_loop);
    assert_eq!(c.violated, vec![Assumption::H_IN_BOUND.to_owned()]);
    assert!(c.reason.as_deref().is_some_and(|r| r.contains("outside the stated uncertainty bound")), "{:?}", c.reason);
    // The stacked Sum with the same constants holds the per-component class; the stacked
    // Both does not (it says nothing where e = 0 and the friction acts).
    for (class, covered) in [("sum", true), ("both", false)] {
        let text = Scenario::built_in("fig5-bench").unwrap().to_toml()
            + &format!("\n[uncertainty]\nclass = \"{class}\"\neta1 = 0.15\neta2 = 0.1\n");
        let c = Scenario::parse(&text, Format::Toml)
            .unwrap()
            .prepare()
            .unwrap()
            .loop_certifier()
            .unwrap()
            .certify()
            .unwrap();
        assert_eq!(c.violated.is_empty(), covered, "{class}: {:?}", c.violated);
    }
}

#[test]
fn a_configured_start_outside_the_region_is_not_certified_for_that_run() {
    // EI* = 1/0.5 − 0.25·10 = −0.5 < 0: open-loop unstable, so no global sector certificate.
    let seg =
        Segment::new(SegmentParams { inertia_density: 0.05, damping: 0.1, elastic: 10.0, stiffness: 1.0, length: 0.5 })
            .unwrap();
    assert!(seg.effective_stiffness() < 0.0);
    let arm = Arm::uniform(2, seg).unwrap();
    let target = vec![Vector2::new(0.1, -0.05); 2];
    let law = Saturated::new(PdFeedforward::new(&arm, 2.0, 0.5, &target, &NoH).unwrap(), 1.0).unwrap();
    let near = ArmState::new(&target, &[Vector2::new(0.05, 0.0); 2]).unwrap();
    let far = ArmState::new(&[Vector2::new(4.0, -4.0); 2], &[Vector2::new(40.0, -40.0); 2]).unwrap();
    let certify = |start: &ArmState| {
        LoopCertifier::new(&arm, &NoH, &law, LoopUncertainty::model())
            .unwrap()
            .initial_state(start.clone())
            .unwrap()
            .certify()
            .unwrap()
    };
    let inside = certify(&near);
    assert!(inside.certified && inside.applies_to_configured_loop, "{:?}", inside.reason);
    let region = inside.region.expect("a local certificate");
    assert!(inside.assumes.contains(&Assumption::INITIAL_IN_REGION.to_owned()));
    assert_bound_holds(&inside, &arm, &NoH, &law, &target, &[near], 3.0);
    let outside = certify(&far);
    // V of the far start, computed here from the returned P.
    assert!(outside.region.is_some_and(|r| v_of(&outside, far.as_slice()) > r), "{region} {outside:?}");
    assert!(!outside.certified && !outside.applies_to_configured_loop);
    assert!(outside.reason.as_deref().unwrap().contains("outside the certified region"), "{:?}", outside.reason);
    assert_eq!(outside.violated, vec![Assumption::INITIAL_IN_REGION.to_owned()]);
    // The saturated run from there indeed leaves: the refusal is not conservatism alone.
    let run = Simulation::new(&arm, &NoH, &mut law.clone())
        .time_span(0.0, 3.0)
        .initial_state(far.clone())
        .run()
        .unwrap()
        .completed()
        .map(|r| r.final_state().unwrap().kappa(0).x.abs())
        .unwrap_or(f64::INFINITY);
    assert!(run > 10.0, "|kappa| after 3 s = {run}");
}

#[test]
fn every_loop_certificate_says_it_is_about_the_exact_flow() {
    let arm = Arm::paper(2).unwrap();
    let pd = Pd::new(20.0, 8.0, &fig5_target()).unwrap();
    let cert = LoopCertifier::new(&arm, &NoH, &pd, LoopUncertainty::model()).unwrap().certify().unwrap();
    assert!(cert.certified && cert.assumes.contains(&Assumption::EXACT_INTEGRATION.to_owned()));
    assert!(cert.violated.is_empty());
}
