//! Property tests of the stability guarantees: whenever the corrected or the tight check
//! certifies, simulated arms under (a) the certificate's adversarial h and (b) random
//! admissible h stay under the envelope `V(0)e^{−rate·t}` at every sample.
//!
//! Seeded (ChaCha, fixed seeds), no failure persistence, shrinking capped at 50 steps.
//! Tolerance on the envelope ratio: 1e-6, for integration error only (dopri5 with
//! rtol = 1e-10, atol = 1e-13; the tight certificate backs off σ by 1e-4 relative).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use flexarm::integrate::ExplicitRk;
use flexarm::prelude::*;
use flexarm::stability::Adversary;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

const ENVELOPE_TOL: f64 = 1e-6;
const HORIZON: f64 = 1.5;

/// Largest envelope ratio seen (positive f64 bits order like the values).
static WORST: AtomicU64 = AtomicU64::new(0);

fn report(name: &str, certified: usize, cases: u32) {
    let worst = f64::from_bits(WORST.load(Ordering::Relaxed));
    eprintln!("{name}: {certified}/{cases} certified; worst V/envelope so far {worst:.9}");
}

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 50, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

#[derive(Debug, Clone)]
struct Case {
    segments: Vec<Segment>,
    k1: f64,
    k2: f64,
    sum: bool,
    /// Direction of (η1, η2) in the positive quadrant.
    angle: f64,
    /// Fraction of the largest certifiable scale.
    fraction: f64,
    target: Vec<Vector2<f64>>,
    e0: Vec<Vector2<f64>>,
    de0: Vec<Vector2<f64>>,
    seed: u64,
}

fn segment() -> impl Strategy<Value = Segment> {
    (0.02f64..0.2, 0.0f64..1.0, 0.2f64..2.0, 0.3f64..5.0, 0.2f64..1.0).prop_map(|(ip, b, c, ei, l)| {
        Segment::new(SegmentParams { inertia_density: ip, damping: b, elastic: c, stiffness: ei, length: l }).unwrap()
    })
}

fn case(fraction: std::ops::Range<f64>) -> impl Strategy<Value = Case> {
    let v2 = |r: f64| (-r..r, -r..r).prop_map(|(a, b)| Vector2::new(a, b));
    (1usize..=3, any::<bool>())
        .prop_flat_map(move |(n, uniform)| {
            let segs = if uniform {
                segment().prop_map(move |s| vec![s; n]).boxed()
            } else {
                prop::collection::vec(segment(), n).boxed()
            };
            (
                segs,
                (0.0f64..60.0, 0.0f64..20.0, any::<bool>(), 0.0f64..std::f64::consts::FRAC_PI_2, fraction.clone()),
                prop::collection::vec(v2(0.5), n),
                prop::collection::vec(v2(0.3), n),
                prop::collection::vec(v2(2.0), n),
                any::<u64>(),
            )
        })
        .prop_map(|(segments, (k1, k2, sum, angle, fraction), target, e0, de0, seed)| Case {
            segments,
            k1,
            k2,
            sum,
            angle,
            fraction,
            target,
            e0,
            de0,
            seed,
        })
}

impl Case {
    fn arm(&self) -> Arm {
        Arm::new(self.segments.clone()).unwrap()
    }

    /// The certifier at `fraction` of the tight check's largest scale, or `None` when the
    /// nominal loop is unstable.
    fn certifier(&self) -> Option<Certifier> {
        let (u1, u2) = (self.angle.cos(), self.angle.sin());
        let unit = if self.sum { UncertaintyBound::sum(u1, u2) } else { UncertaintyBound::both(u1, u2) }.unwrap();
        let c = Certifier::with_bound(&self.arm(), self.k1, self.k2, unit).unwrap();
        let s = c.max_uncertainty_scale()?;
        let s = if s.is_finite() { s * self.fraction } else { 1.0 };
        Some(c.rebound(UncertaintyBound::new(unit.class(), s * u1, s * u2).unwrap()))
    }

    fn simulate(&self, h: &dyn HModel) -> Result<Trajectory, TestCaseError> {
        let arm = self.arm();
        let mut pd = PdFeedforward::linear(&arm, self.k1, self.k2, &self.target).unwrap();
        let kappa: Vec<Vector2<f64>> = self.target.iter().zip(&self.e0).map(|(t, e)| t + e).collect();
        let init = ArmState::new(&kappa, &self.de0).unwrap();
        Simulation::new(&arm, h, &mut pd)
            .integrator(ExplicitRk::dopri5(1e-10, 1e-13).unwrap())
            .time_span(0.0, HORIZON)
            .output_interval(0.02)
            .initial_state(init)
            .run()
            .and_then(flexarm::Run::completed)
            .map_err(|e| TestCaseError::fail(format!("simulation failed: {e}")))
    }

    fn check(&self, cert: &Certificate, h: &dyn HModel, what: &str) -> Result<(), TestCaseError> {
        let traj = self.simulate(h)?;
        let env = cert.envelope(&traj, &self.target).unwrap();
        WORST.fetch_max(env.worst_ratio.to_bits(), Ordering::Relaxed);
        prop_assert!(
            env.holds(ENVELOPE_TOL),
            "{what}: V/envelope = {} at t = {} (rate {}, {:?})",
            env.worst_ratio,
            env.worst_time,
            cert.rate,
            cert.bound
        );
        Ok(())
    }
}

#[test]
fn simulated_error_stays_under_tight_envelope_with_adversarial_h() {
    let certified = AtomicUsize::new(0);
    runner(700, 21)
        .run(&case(0.05..0.98), |c| {
            let Some(certifier) = c.certifier() else { return Ok(()) };
            let cert = certifier.tight().unwrap();
            if !cert.is_guarantee() {
                return Ok(());
            }
            certified.fetch_add(1, Ordering::Relaxed);
            let adversary = Adversary::new(&cert, &c.arm(), &c.target).unwrap();
            c.check(&cert, &adversary, "tight + adversary")
        })
        .unwrap();
    let n = certified.load(Ordering::Relaxed);
    report("tight + adversary", n, 700);
    assert!(n > 500, "only {n} of 700 cases certified");
}

#[test]
fn simulated_error_stays_under_tight_envelope_with_random_admissible_h() {
    let certified = AtomicUsize::new(0);
    runner(500, 22)
        .run(&case(0.05..0.98), |c| {
            let Some(certifier) = c.certifier() else { return Ok(()) };
            let cert = certifier.tight().unwrap();
            if !cert.is_guarantee() {
                return Ok(());
            }
            certified.fetch_add(1, Ordering::Relaxed);
            let random = RandomAdmissible::new(cert.bound, &c.target, c.seed).unwrap();
            c.check(&cert, &random, "tight + random admissible")
        })
        .unwrap();
    let n = certified.load(Ordering::Relaxed);
    report("tight + random", n, 500);
    assert!(n > 350, "only {n} of 500 cases certified");
}

#[test]
fn simulated_error_stays_under_corrected_envelope_with_adversarial_and_random_h() {
    let certified = AtomicUsize::new(0);
    runner(400, 23)
        .run(&case(0.005..0.3), |c| {
            let Some(certifier) = c.certifier() else { return Ok(()) };
            let cert = certifier.corrected();
            if !cert.is_guarantee() {
                return Ok(());
            }
            certified.fetch_add(1, Ordering::Relaxed);
            let adversary = Adversary::new(&cert, &c.arm(), &c.target).unwrap();
            c.check(&cert, &adversary, "corrected + adversary")?;
            let random = RandomAdmissible::new(cert.bound, &c.target, c.seed).unwrap();
            c.check(&cert, &random, "corrected + random admissible")
        })
        .unwrap();
    let n = certified.load(Ordering::Relaxed);
    report("corrected + adversary/random", n, 400);
    assert!(n > 100, "only {n} of 400 cases certified");
}

/// The tight rate never exceeds twice the nominal decay (σ ≤ slowest pole), grows as the
/// uncertainty shrinks, and every slack it reports is positive.
#[test]
fn tight_rate_is_bounded_by_nominal_decay_and_monotone_in_uncertainty() {
    runner(400, 24)
        .run(&case(0.05..0.999), |c| {
            let Some(certifier) = c.certifier() else { return Ok(()) };
            let cert = certifier.tight().unwrap();
            prop_assert!(cert.certified, "fraction {} of the max scale must certify", c.fraction);
            prop_assert!(cert.state_rate() < certifier.nominal_decay());
            prop_assert!(cert.slacks.iter().all(|s| s.value > -1e-12), "{:?}", cert.slacks);
            let b = certifier.bound();
            let smaller = certifier.rebound(UncertaintyBound::new(b.class(), 0.5 * b.eta1(), 0.5 * b.eta2()).unwrap());
            let better = smaller.tight().unwrap();
            prop_assert!(better.rate >= cert.rate * (1.0 - 1e-6), "{} < {}", better.rate, cert.rate);
            Ok(())
        })
        .unwrap();
}
