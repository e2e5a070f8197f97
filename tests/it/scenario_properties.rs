//! Arbitrary numbers in every numeric field of a scenario never panic the library: each
//! scenario is refused with an error naming a key, or runs to an outcome.

use flexarm::model::{SegmentParams, UncertaintyClass};
use flexarm::scenario::{
    ControllerSpec, Feedforward, HSpec, InitialSpec, IntegratorKind, IntegratorSpec, Law, Scenario, SegmentSpec,
    TargetSpec, UncertaintySpec,
};
use std::cell::Cell;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// Mostly plausible values, so that many scenarios get past validation and run, with the
/// awkward ones (negative, 0, ±∞, NaN, extremes, subnormals) mixed into every field.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        150 => 0.01f64..5.0,
        1 => -10.0f64..10.0,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE / 4.0),
        1 => any::<f64>(),
    ]
}

const UNCERTAINTY_CLASSES: [UncertaintyClass; 4] =
    [UncertaintyClass::Both, UncertaintyClass::Sum, UncertaintyClass::ComponentBoth, UncertaintyClass::ComponentSum];

fn pairs(n: usize) -> impl Strategy<Value = Vec<[f64; 2]>> {
    prop_oneof![
        9 => prop::collection::vec([number(), number()], n..=n),
        1 => prop::collection::vec([number(), number()], 0..=n + 1),
    ]
}

fn scenario() -> impl Strategy<Value = Scenario> {
    (1usize..4).prop_flat_map(|n| {
        (
            (prop_oneof![4 => Just(n), 1 => Just(0usize), 1 => Just(1_000_000_000_000usize)], number(), number()),
            [number(), number(), number(), number(), number()],
            (pairs(n), prop::option::of((pairs(n), pairs(n)))),
            (any::<bool>(), any::<bool>(), number(), number(), prop::option::of(number()), prop::option::of(number())),
            (0usize..3, number(), number()),
            (0usize..IntegratorKind::ALL.len(), number(), number(), number()),
        )
            .prop_map(|(top, plant, (target, initial), c, (hk, ha, hb), (m, rtol, atol, dt))| Scenario {
                segments: top.0,
                t_end: top.1,
                output_dt: top.2,
                plant: SegmentParams {
                    inertia_density: plant[0],
                    damping: plant[1],
                    elastic: plant[2],
                    stiffness: plant[3],
                    length: plant[4],
                },
                segment: Vec::new(),
                target: TargetSpec { kappa: target },
                initial: initial.map(|(k, d)| InitialSpec { kappa: Some(k), dkappa: Some(d) }),
                controller: ControllerSpec {
                    law: if c.0 { Law::Pd } else { Law::PdFeedforward },
                    feedforward: (!c.0).then_some(if c.1 { Feedforward::Model } else { Feedforward::Linear }),
                    k1: c.2.into(),
                    k2: c.3.into(),
                    torque_limit: c.4,
                    sample_period: c.5,
                },
                h: match hk {
                    0 => HSpec::None,
                    1 => HSpec::SineViscous { a: ha, mu: hb },
                    _ => HSpec::Gravity { g: ha },
                },
                uncertainty: None,
                integrator: IntegratorSpec { method: IntegratorKind::ALL[m], rtol, atol, dt },
                excitation: None,
            })
            .prop_flat_map(|s| {
                let n = s.segments.min(4);
                (
                    Just(s),
                    prop::option::of((
                        0usize..UNCERTAINTY_CLASSES.len(),
                        number(),
                        number(),
                        prop::option::of(number()),
                        prop::option::of(number()),
                    )),
                    // `[[segment]]` tables: up to one more than there are segments (refused),
                    // each setting any of the five plant keys.
                    prop::collection::vec(prop::array::uniform5(prop::option::of(number())), 0..=n + 1),
                )
                    .prop_map(|(mut s, u, tables)| {
                        s.uncertainty = u.map(|(class, eta1, eta2, eta0, scale)| UncertaintySpec {
                            class: Some(UNCERTAINTY_CLASSES[class]),
                            eta1: Some(eta1),
                            eta2: Some(eta2),
                            eta0,
                            scale,
                            ..UncertaintySpec::default()
                        });
                        s.segment = tables
                            .into_iter()
                            .map(|k| SegmentSpec {
                                inertia: k[0],
                                damping: k[1],
                                elastic: k[2],
                                stiffness: k[3],
                                length: k[4],
                            })
                            .collect();
                        s
                    })
            })
    })
}

#[test]
fn arbitrary_numeric_fields_never_panic_the_library() {
    let mut runner = TestRunner::new_with_rng(
        Config { cases: 3000, failure_persistence: None, max_shrink_iters: 200, ..Config::default() },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[11; 32]),
    );
    let (refused, ran) = (Cell::new(0u32), Cell::new(0u32));
    runner
        .run(&scenario(), |s| {
            match s.prepare() {
                Err(e) => {
                    prop_assert!(!e.key.is_empty(), "an error must name its key: {e}");
                    refused.set(refused.get() + 1);
                }
                Ok(_) => {
                    // Keep runs short: the property is about panics, not about long runs.
                    let mut short = s.clone();
                    short.t_end = short.t_end.min(0.5);
                    short.output_dt = short.output_dt.max(short.t_end / 50.0);
                    if short.integrator.method.is_fixed_step() {
                        short.integrator.dt = short.integrator.dt.max(short.t_end / 2000.0);
                    }
                    match short.run() {
                        Ok(run) => prop_assert!(!run.outcome.is_completed() || !run.trajectory.is_empty()),
                        Err(e) => prop_assert!(!e.key.is_empty()),
                    }
                    ran.set(ran.get() + 1);
                }
            }
            Ok(())
        })
        .unwrap();
    let (refused, ran) = (refused.get(), ran.get());
    eprintln!("{refused} refused, {ran} ran");
    assert!(ran > 10, "the generator must also produce valid scenarios ({ran} ran)");
}
