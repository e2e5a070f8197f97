//! The robust certificate over a parameter box, against independent references: the point
//! certificate, a dense grid of per-plant tight rates, simulations of plants drawn in the
//! box (corners included) under the hardest admissible h for the cell's `P` and random
//! admissible h, and closed-form rest points.
//!
//! The soundness property runs `FLEXARM_PROPTEST_CASES` cases (default 256).

use std::sync::atomic::{AtomicUsize, Ordering};

use flexarm::model::{PARAMETER_NAMES, ParameterBox, params_array, params_from_array};
use flexarm::prelude::*;
use flexarm::stability::{
    LoopCertificate, LoopCertifier, LoopUncertainty, RobustCertificate, RobustCertifier, robust::ROBUST_TOLERANCE,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

use crate::common;
use crate::stability_loop::{admissible, cases, runner, v_of, worst_ratio};

/// Relative allowance on the bound for integration error (as the loop certificate's tests).
const TOL: f64 = 1e-6;

fn fig5_target(n: usize) -> Vec<Vector2<f64>> {
    vec![Vector2::new(-PI / 14.0, -PI / 24.0); n]
}

fn interval(nominal: f64, lo: f64, hi: f64) -> Option<[f64; 2]> {
    Some([nominal * (1.0 - lo), nominal * (1.0 + hi)])
}

/// The README box: ±20 % on EI and c, I_p in [0.04, 0.07].
fn readme_box() -> ParameterBox {
    ParameterBox::new(Some([0.04, 0.07]), None, Some([0.64, 0.96]), Some([1.6, 2.4]), None).unwrap()
}

fn robust(arm: &Arm, h: &dyn HModel, law: &dyn Controller, u: LoopUncertainty, b: ParameterBox) -> RobustCertificate {
    RobustCertifier::new(arm, h, law, u, b).unwrap().certify().unwrap()
}

/// The per-plant tight rate of the plant with every segment at `x` (all five parameters).
fn plant_rate(n: usize, x: [f64; 5], k1: f64, k2: f64, bound: UncertaintyBound) -> f64 {
    let arm = Arm::uniform(n, Segment::new(params_from_array(x)).unwrap()).unwrap();
    let c = Certifier::with_bound(&arm, k1, k2, bound).unwrap().tight().unwrap();
    if c.certified { c.rate } else { 0.0 }
}

/// The minimum of [`plant_rate`] over a grid of `steps` points per uncertain parameter.
fn grid_min(nominal: SegmentParams, b: &ParameterBox, steps: usize, k1: f64, k2: f64, bound: UncertaintyBound) -> f64 {
    let iv = b.intervals();
    let dims: Vec<usize> = (0..5).filter(|&k| iv[k].is_some()).collect();
    let mut worst = f64::INFINITY;
    let total = steps.pow(dims.len() as u32);
    for idx in 0..total {
        let mut x = params_array(nominal);
        let mut r = idx;
        for &k in &dims {
            let [lo, hi] = iv[k].unwrap();
            x[k] = lo + (hi - lo) * (r % steps) as f64 / (steps - 1) as f64;
            r /= steps;
        }
        worst = worst.min(plant_rate(1, x, k1, k2, bound));
    }
    worst
}

#[test]
fn a_box_of_width_1e9_gives_the_point_certificate_to_1e6() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target(2);
    for (h, linear) in [(SineViscous::new(-0.3, -0.1).unwrap(), true), (SineViscous::new(0.4, 0.05).unwrap(), false)] {
        let law: Box<dyn Controller> = if linear {
            Box::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap())
        } else {
            Box::new(PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap())
        };
        // The robust certificate verifies a per-component class through the stacked class it
        // implies: compare with the point certificate of that stacked class, taken over the
        // box's lengths (the stated bound must cover the configured h on every plant).
        let w = 1e-9;
        let flat: Vec<f64> = target.iter().flat_map(|v| [v.x, v.y]).collect();
        let own = h.over_lengths(&arm, [0.5, 0.5 + w], &flat).unwrap().0;
        let stacked = LoopUncertainty::new(Some(own.stacked()), 0.0, 1.0).unwrap();
        let point = LoopCertifier::new(&arm, &h, &*law, stacked).unwrap().certify().unwrap();
        let b = ParameterBox::new(
            Some([0.05, 0.05 + w]),
            Some([0.5 - w, 0.5]),
            Some([0.8, 0.8 + w]),
            Some([2.0 - w, 2.0 + w]),
            Some([0.5, 0.5 + w]),
        )
        .unwrap();
        let r = robust(&arm, &h, &*law, stacked, b);
        assert!(point.certified && r.certified, "{:?}", r.reason);
        assert!((r.rate - point.rate).abs() <= 1e-6 * point.rate, "robust {} point {}", r.rate, point.rate);
        assert!(
            (r.cells[0].v_inf - point.v_inf).abs() <= 1e-4 * point.v_inf.max(1e-12),
            "{} {}",
            r.cells[0].v_inf,
            point.v_inf
        );
    }
}

#[test]
fn the_robust_rate_is_within_5_percent_of_the_grid_minimum_of_the_per_plant_tight_rate() {
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let default = SegmentParams::default();
    // EI* = EI/l − lc/2 = EI − 0.4 for l = 1, c = 0.8: EI in [0.38, 0.5] spans EI* ≈ 0.
    let soft = SegmentParams { length: 1.0, stiffness: 0.44, ..default };
    let cases = [
        (default, ParameterBox::new(Some([0.04, 0.08]), None, interval(0.8, 0.2, 0.2), interval(2.0, 0.2, 0.2), None)),
        (soft, ParameterBox::new(None, None, None, Some([0.38, 0.5]), None)),
        (default, ParameterBox::new(None, Some([0.3, 0.7]), None, None, Some([0.45, 0.55]))),
        (
            default,
            ParameterBox::new(
                interval(0.05, 0.1, 0.1),
                interval(0.5, 0.1, 0.1),
                interval(0.8, 0.1, 0.1),
                interval(2.0, 0.1, 0.1),
                interval(0.5, 0.1, 0.1),
            ),
        ),
    ];
    for (k, (nominal, b)) in cases.into_iter().enumerate() {
        let b = b.unwrap();
        let arm = Arm::uniform(1, Segment::new(nominal).unwrap()).unwrap();
        let target = fig5_target(1);
        let law = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
        let t = std::time::Instant::now();
        let r = robust(&arm, &h, &law, LoopUncertainty::model(), b);
        let elapsed = t.elapsed();
        let bound = h.bound(&arm);
        let grid = grid_min(nominal, &b, if k == 3 { 5 } else { 9 }, 20.0, 8.0, bound);
        eprintln!(
            "box {k}: robust rate {:.6} over {} cells ({} examined, {elapsed:?}), grid minimum {grid:.6}, ratio {:.4}",
            r.rate,
            r.cells.len(),
            r.cells_examined,
            r.rate / grid
        );
        assert!(r.certified, "box {k}: {:?}", r.reason);
        assert!(r.rate <= grid * (1.0 + 1e-9), "box {k}: the rate exceeds a plant's own");
        assert!(r.rate >= 0.95 * grid, "box {k}: {} < 0.95 x {grid}", r.rate);
    }
}

#[test]
fn growing_the_box_never_raises_the_rate_beyond_the_tolerance() {
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let arm = Arm::paper(1).unwrap();
    let target = fig5_target(1);
    let law = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
    let nominal = params_array(SegmentParams::default());
    let widths = prop::collection::vec((0.0f64..0.3, 0.0f64..0.3, 1.0f64..2.0, any::<bool>()), 5);
    // Each case certifies two boxes (a shape search per cell): an eighth of the cases.
    let config =
        Config { cases: (cases() / 8).max(8), failure_persistence: None, max_shrink_iters: 10, ..Config::default() };
    let mut config = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[41; 32]));
    let checked = AtomicUsize::new(0);
    config
        .run(&(widths, 0usize..5), |(w, grow)| {
            let make = |scale: f64, extra: Option<usize>| {
                let iv: Vec<Option<[f64; 2]>> = (0..5)
                    .map(|k| {
                        let (lo, hi, f, on) = w[k];
                        let s = if extra == Some(k) || scale > 1.0 { f * scale } else { 1.0 };
                        // Lower bounds stay > 0: widths up to 30 % times at most 2·1.3.
                        (on || extra == Some(k))
                            .then(|| [nominal[k] * (1.0 - (lo * s).min(0.9)), nominal[k] * (1.0 + hi * s)])
                    })
                    .collect();
                ParameterBox::new(iv[0], iv[1], iv[2], iv[3], iv[4]).unwrap()
            };
            let small = make(1.0, None);
            let large = make(1.3, Some(grow));
            let (a, b) = (
                robust(&arm, &h, &law, LoopUncertainty::model(), small),
                robust(&arm, &h, &law, LoopUncertainty::model(), large),
            );
            if !a.certified {
                prop_assert!(!b.certified || b.rate <= 1e-12, "the larger box certifies where the smaller does not");
                return Ok(());
            }
            checked.fetch_add(1, Ordering::Relaxed);
            let allowed = a.rate / (1.0 - ROBUST_TOLERANCE) * (1.0 + 1e-9);
            prop_assert!(b.rate <= allowed, "grown box rate {} > {} (small box {})", b.rate, allowed, a.rate);
            Ok(())
        })
        .unwrap();
    assert!(checked.load(Ordering::Relaxed) > 0);
}

#[test]
fn the_corner_equilibrium_the_nominal_feedforward_moves_is_covered_by_its_cell() {
    // h = 0: at rest (EI* + c*k1) κ = c*(τ_d + k1 κ_d) with τ_d = EI*_n κ_d / c*_n, closed form.
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target(2);
    let law = PdFeedforward::new(&arm, 20.0, 8.0, &target, &NoH).unwrap();
    let r = robust(&arm, &NoH, &law, LoopUncertainty::model(), readme_box());
    assert!(r.certified, "{:?}", r.reason);
    let corner = Segment::new(SegmentParams { stiffness: 1.6, elastic: 0.96, ..SegmentParams::default() }).unwrap();
    let nominal = Segment::default();
    let ratio = corner.input_gain() * (nominal.effective_stiffness() / nominal.input_gain() + 20.0)
        / (corner.effective_stiffness() + corner.input_gain() * 20.0);
    assert!((ratio - 1.31).abs() < 0.005, "{ratio}");
    let rest: Vec<f64> = target.iter().flat_map(|t| [t.x * ratio, t.y * ratio]).collect();
    let state: Vec<f64> = rest.iter().copied().chain(std::iter::repeat_n(0.0, 4)).collect();
    for x in [[0.04, 0.5, 0.96, 1.6, 0.5], [0.07, 0.5, 0.96, 1.6, 0.5]] {
        let cell = cell_of(&r, &x).expect("a cell holds the corner");
        let v = v_of(&cell, &state);
        assert!(v <= cell.v_inf, "V at the corner's rest point {v} > v_inf {}", cell.v_inf);
    }
}

#[test]
fn sampled_and_saturated_loops_and_uncertifiable_plants_are_refused_with_the_reason() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target(2);
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let pd = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
    let sampled = Sampled::new(pd.clone(), 0.002).unwrap();
    let r = robust(&arm, &h, &sampled, LoopUncertainty::model(), readme_box());
    assert!(!r.certified && r.reason.as_deref().unwrap().contains("sampled loop"), "{:?}", r.reason);
    let saturated = Saturated::new(pd.clone(), 50.0).unwrap();
    let r = robust(&arm, &h, &saturated, LoopUncertainty::model(), readme_box());
    assert!(!r.certified && r.reason.as_deref().unwrap().contains("saturation"), "{:?}", r.reason);
    // Gains too low for the softest corner with a large bound: the plant's own check fails.
    let weak = PdFeedforward::new(&arm, 1.0, 0.5, &target, &h).unwrap();
    let big = LoopUncertainty::new(Some(UncertaintyBound::sum(3.0, 1.0).unwrap()), 0.0, 1.0).unwrap();
    let point = LoopCertifier::new(&arm, &h, &weak, big).unwrap().certify().unwrap();
    let r = robust(&arm, &h, &weak, big, readme_box());
    assert!(!r.certified && r.rate == 0.0);
    let worst = r.worst_plant.expect("the uncertifiable plant is reported");
    let x = [worst.inertia, worst.damping, worst.elastic, worst.stiffness, worst.length];
    assert_eq!(plant_rate(1, x, 1.0, 0.5, UncertaintyBound::sum(3.0, 1.0).unwrap()), 0.0, "{worst:?} {point:?}");
    // A budget of one cell on a wide box whose single cell does not verify (its corners and
    // centre do): undecided, never a pass.
    let h2 = SineViscous::new(-0.06, -0.02).unwrap();
    let law = PdFeedforward::new(&arm, 20.0, 2.0, &target, &h2).unwrap();
    let small = LoopUncertainty::model();
    let wide =
        ParameterBox::new(Some([0.01, 0.2]), Some([0.05, 1.0]), Some([0.3, 1.2]), Some([1.0, 4.0]), None).unwrap();
    let certifier = |cells| RobustCertifier::new(&arm, &h2, &law, small, wide).unwrap().max_cells(cells);
    let one = certifier(1).certify().unwrap();
    assert!(!one.certified && one.rate == 0.0 && one.cells.is_empty());
    assert_eq!(one.reason.as_deref(), Some("undecided after 1 cells"));
}

#[test]
fn a_spent_cell_budget_is_undecided_never_a_pass_below_the_tolerance() {
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let nominal = SegmentParams::default();
    let b =
        ParameterBox::new(Some([0.04, 0.08]), None, interval(0.8, 0.2, 0.2), interval(2.0, 0.2, 0.2), None).unwrap();
    let arm = Arm::uniform(1, Segment::new(nominal).unwrap()).unwrap();
    let target = fig5_target(1);
    let law = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
    let certifier = || RobustCertifier::new(&arm, &h, &law, LoopUncertainty::model(), b).unwrap();
    // The whole box verifies as one cell (a loose tolerance stops there) ...
    let coarse = certifier().tolerance(0.99).unwrap().certify().unwrap();
    assert!(coarse.certified && coarse.cells_examined == 1, "{coarse:?}");
    // ... at a rate the default tolerance refines further.
    let full = certifier().certify().unwrap();
    let reference = grid_min(nominal, &b, 9, 20.0, 8.0, h.bound(&arm));
    assert!(full.certified && full.cells_examined > 1 && full.rate > coarse.rate, "{full:?}");
    assert!(full.rate >= (1.0 - ROBUST_TOLERANCE) * reference, "{} vs grid {reference}", full.rate);
    // Every budget below what the search needs is undecided, never the coarse pass.
    for cells in 1..full.cells_examined {
        let r = certifier().max_cells(cells).certify().unwrap();
        assert!(!r.certified && r.rate == 0.0 && r.cells.is_empty(), "{cells} cells: {r:?}");
        assert_eq!(r.reason, Some(format!("undecided after {} cells", r.cells_examined)));
        assert!(r.cells_examined <= cells);
    }
    assert_eq!(certifier().max_cells(full.cells_examined).certify().unwrap(), full);
}

/// An h-model that does not say how it depends on the lengths (the default `over_lengths`).
struct Opaque;

impl HModel for Opaque {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        SineViscous::new(0.2, 0.0).unwrap().accumulate(arm, kappa, dkappa, h)
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        SineViscous::new(0.2, 0.0).unwrap().bound(arm)
    }
}

#[test]
fn an_uncertain_length_widens_the_h_models_class_so_its_own_h_at_the_length_corners_obeys_its_cell() {
    let arm = Arm::paper(2).unwrap();
    let target = fig5_target(2);
    let lengths = ParameterBox::new(None, None, None, None, Some([0.35, 0.65])).unwrap();
    let h = SineViscous::new(0.6, 0.05).unwrap();
    let law = PdFeedforward::new(&arm, 12.0, 4.0, &target, &h).unwrap();
    let widened = robust(&arm, &h, &law, LoopUncertainty::model(), lengths);
    assert!(widened.certified, "{:?}", widened.reason);
    // The class is the model's at l = 0.65 (η1 = 0.6·0.65), not at the nominal 0.5: the
    // longest plant's own tight rate with that class bounds the robust rate.
    let nominal_class =
        plant_rate(2, [0.05, 0.5, 0.8, 2.0, 0.65], 12.0, 4.0, h.bound(&Arm::paper(2).unwrap()).stacked());
    let own = plant_rate(
        2,
        [0.05, 0.5, 0.8, 2.0, 0.65],
        12.0,
        4.0,
        UncertaintyBound::component_sum(0.6 * 0.65, 0.05).unwrap().stacked(),
    );
    assert!(own < nominal_class && widened.rate <= own * (1.0 + 1e-9), "{} {own} {nominal_class}", widened.rate);
    let start = ArmState::new(&[Vector2::new(0.3, -0.2); 2], &[Vector2::new(-1.0, 0.5); 2]).unwrap();
    for l in [0.35, 0.65] {
        let x = [0.05, 0.5, 0.8, 2.0, l];
        let truth = Arm::uniform(2, Segment::new(params_from_array(x)).unwrap()).unwrap();
        let ratio = |r: &RobustCertificate| {
            let cert = cell_of(r, &x).expect("a cell holds the corner");
            let mut pd = PdFeedforward::new(&arm, 12.0, 4.0, &target, &h).unwrap();
            worst_ratio(&truth, &h, &mut pd, &cert, &start, 3.0)
        };
        let w = ratio(&widened);
        assert!(w <= 1.0 + TOL, "length {l}: V/bound {w}");
    }
    let opaque = PdFeedforward::new(&arm, 12.0, 4.0, &target, &Opaque).unwrap();
    let refused = robust(&arm, &Opaque, &opaque, LoopUncertainty::model(), lengths);
    assert!(
        !refused.certified && refused.reason.as_deref().unwrap().contains("uncertain segment length"),
        "{refused:?}"
    );
    // An exact length needs nothing from the model.
    let exact = ParameterBox::new(None, None, None, Some([1.8, 2.2]), None).unwrap();
    assert!(robust(&arm, &Opaque, &opaque, LoopUncertainty::model(), exact).certified);
}

#[test]
fn parameter_boxes_are_validated_naming_the_parameter() {
    let err = |r: flexarm::Result<ParameterBox>| match r {
        Err(flexarm::Error::InvalidParameter { field, .. }) => field,
        other => panic!("expected an error, got {other:?}"),
    };
    assert_eq!(err(ParameterBox::new(None, None, None, Some([2.4, 1.6]), None)), "stiffness");
    assert_eq!(err(ParameterBox::new(Some([0.0, 0.07]), None, None, None, None)), "inertia");
    assert_eq!(err(ParameterBox::new(None, None, None, None, Some([-0.1, 0.5]))), "length");
    assert_eq!(err(ParameterBox::new(None, Some([-0.1, 0.5]), None, None, None)), "damping");
    assert_eq!(err(ParameterBox::new(None, None, Some([f64::NAN, 0.5]), None, None)), "elastic");
    assert!(ParameterBox::new(None, Some([0.0, 0.5]), Some([0.0, 0.9]), None, None).is_ok());
    let b = ParameterBox::new(None, None, None, Some([2.1, 2.4]), None).unwrap();
    match b.check_nominal(&Arm::paper(2).unwrap()) {
        Err(flexarm::Error::InvalidParameter { field, value, .. }) => {
            assert_eq!((field.as_str(), value), ("stiffness", 2.0))
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(PARAMETER_NAMES, ["inertia", "damping", "elastic", "stiffness", "length"]);
}

/// The cell of `r` holding the plant `x` (every segment at `x`), as a loop certificate.
pub(crate) fn cell_of(r: &RobustCertificate, x: &[f64; 5]) -> Option<LoopCertificate> {
    let k = |name: &str| PARAMETER_NAMES.iter().position(|n| *n == name).unwrap();
    let cell = r.cells.iter().find(|c| c.cell.iter().all(|(name, [lo, hi])| *lo <= x[k(name)] && x[k(name)] <= *hi))?;
    Some(LoopCertificate {
        certified: true,
        reason: None,
        center: cell.center.clone(),
        p: cell.p.clone(),
        rate: cell.rate,
        gain: cell.gain,
        v_inf: cell.v_inf,
        region: None,
        bound: UncertaintyBound::zero(),
        eta0: 0.0,
        offset: 0.0,
        assumes: Vec::new(),
        applies_to_configured_loop: true,
        violated: Vec::new(),
        margin: 0.0,
    })
}

/// The box-wide certificate for a plant whose segments lie at `xs`: per segment the `P`
/// of its cell, the robust rate, gain and floor.
fn mixed(r: &RobustCertificate, xs: &[[f64; 5]]) -> LoopCertificate {
    let mut c = cell_of(r, &xs[0]).expect("a cell holds segment 0");
    for (i, x) in xs.iter().enumerate() {
        c.p[i] = cell_of(r, x).expect("a cell holds every segment").p[i];
    }
    if xs.iter().any(|x| cell_of(r, x).unwrap().p != c.p || x != &xs[0]) {
        (c.rate, c.gain, c.v_inf) = (r.rate, r.gain, r.v_inf);
    }
    c
}

#[test]
fn simulated_plants_of_the_box_satisfy_the_bound_of_their_cell_at_every_sample() {
    let checked = AtomicUsize::new(0);
    let worst = std::sync::Mutex::new(0.0f64);
    let pick = prop::collection::vec((0usize..3, 0.0f64..1.0), 5);
    let strategy = (
        (0.03f64..0.08, 0.2f64..0.8, 0.5f64..1.0, 1.5f64..3.0, 0.4f64..0.6),
        1usize..=2,
        prop::collection::vec(prop::option::of((0.0f64..0.25, 0.0f64..0.25)), 5),
        (5.0f64..30.0, 2.0f64..10.0, any::<bool>()),
        (-0.5f64..0.5, -0.2f64..0.2, 0.0f64..0.05),
        prop::collection::vec(pick, 2),
        (-0.5f64..0.5, -2.0f64..2.0),
    );
    runner(43)
        .run(&strategy, |((ip, b, c, ei, l), n, widths, (k1, k2, model_ff), (a, mu, eta0), picks, (e0, de0))| {
            let nominal = [ip, b, c, ei, l];
            let iv: Vec<Option<[f64; 2]>> =
                (0..5).map(|k| widths[k].map(|(lo, hi)| [nominal[k] * (1.0 - lo), nominal[k] * (1.0 + hi)])).collect();
            let plants = ParameterBox::new(iv[0], iv[1], iv[2], iv[3], iv[4]).unwrap();
            let arm = Arm::uniform(n, Segment::new(params_from_array(nominal)).unwrap()).unwrap();
            let target = fig5_target(n);
            let h = SineViscous::new(a, mu).unwrap();
            let law: Box<dyn Controller> = if model_ff {
                Box::new(PdFeedforward::new(&arm, k1, k2, &target, &h).unwrap())
            } else {
                Box::new(PdFeedforward::linear(&arm, k1, k2, &target).unwrap())
            };
            let u = LoopUncertainty::new(None, eta0, 1.0).unwrap();
            let r = robust(&arm, &h, &*law, u, plants);
            if !r.certified {
                return Ok(());
            }
            checked.fetch_add(1, Ordering::Relaxed);
            // Each segment's plant: per parameter the lower corner, the upper one or a
            // uniform draw inside.
            let xs: Vec<[f64; 5]> = (0..n)
                .map(|i| {
                    std::array::from_fn(|k| match iv[k] {
                        None => nominal[k],
                        Some([lo, hi]) => match picks[i][k].0 {
                            0 => lo,
                            1 => hi,
                            _ => lo + (hi - lo) * picks[i][k].1,
                        },
                    })
                })
                .collect();
            let truth = Arm::new(xs.iter().map(|x| Segment::new(params_from_array(*x)).unwrap()).collect()).unwrap();
            let mut cert = mixed(&r, &xs);
            // The class the certificate covers: the model's own, widened over an uncertain length.
            let own = match iv[4] {
                Some(lengths) => {
                    let flat: Vec<f64> = target.iter().flat_map(|v| [v.x, v.y]).collect();
                    let (b, shift) = h.over_lengths(&arm, lengths, &flat).unwrap();
                    let (b, e) = u.effective(b);
                    (b, e + shift)
                }
                None => u.effective(h.bound(&arm)),
            };
            (cert.bound, cert.eta0) = own;
            let start = ArmState::new(&vec![Vector2::new(e0, -e0); n], &vec![Vector2::new(de0, 0.5 * de0); n]).unwrap();
            let mut hs = admissible(&cert, &arm, &h, &target);
            // The plant's own h, on its own lengths.
            hs.push(Box::new(h));
            for hh in &hs {
                let mut controller = if model_ff {
                    Box::new(PdFeedforward::new(&arm, k1, k2, &target, &h).unwrap()) as Box<dyn Controller>
                } else {
                    Box::new(PdFeedforward::linear(&arm, k1, k2, &target).unwrap())
                };
                let ratio = worst_ratio(&truth, &**hh, &mut *controller, &cert, &start, 3.0);
                let mut w = worst.lock().unwrap();
                *w = w.max(ratio);
                if ratio.is_nan() || ratio > 1.0 + TOL {
                    return Err(TestCaseError::fail(format!("ratio {ratio} for plant {xs:?} in {plants:?}")));
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "robust certificate: {} certified of {} cases; worst V/bound {}",
        checked.load(Ordering::Relaxed),
        cases(),
        worst.lock().unwrap()
    );
    assert!(checked.load(Ordering::Relaxed) > cases() as usize / 4);
}

/// Neither the loop certificate nor the robust one asked for `rate` (`certify --rate`)
/// certifies `scenario`, and both give a reason containing `why`.
fn assert_loop_and_box_refuse(scenario: &flexarm::scenario::Scenario, rate: f64, why: &str, case: &str) {
    let prepared = scenario.prepare().unwrap();
    let looped = prepared.loop_certifier().unwrap().certify().unwrap();
    let robust = prepared.robust_certificate_for(Some(rate)).unwrap().unwrap();
    for (name, certified, reason) in
        [("loop", looped.certified, &looped.reason), ("robust", robust.certified, &robust.reason)]
    {
        assert!(!certified, "{case}: {name}");
        assert!(reason.as_deref().is_some_and(|r| r.contains(why)), "{case}: {name}: {reason:?}");
    }
}

#[test]
fn a_saturated_loop_whose_start_lies_outside_every_region_is_certified_neither_by_the_box_nor_by_design() {
    // From a review: open-loop unstable segments (EI* = -1), a torque limit of 1 and a
    // start far from the target. Only a local (region) certificate exists, and the start is
    // outside it. The robust path behind `certify --rate` and `design` used to drop the
    // start and report "certified" for the gains below, whose run falls away.
    use flexarm::scenario::{Format, Scenario};
    use flexarm::stability::design::DesignOptions;
    let text = |k1: f64, k2: f64| {
        format!(
            "segments = 2\nt_end = 5.0\n[plant]\nlength = 2.0\nelastic = 2.0\nstiffness = 2.0\n\
             [target]\nkappa = [[-0.2, -0.1], [-0.2, -0.1]]\n[initial]\nkappa = [[3.0, 3.0], [3.0, 3.0]]\n\
             [controller]\nlaw = \"pd-feedforward\"\nk1 = {k1}\nk2 = {k2}\ntorque_limit = 1.0\n"
        )
    };
    let designed_before = Scenario::parse(&text(0.622321152868073, 0.0), Format::Toml).unwrap();
    assert!(common::final_distance(&designed_before) > 100.0, "the run the old verdict covered does fall away");
    for scenario in [designed_before, Scenario::parse(&text(5.0, 2.0), Format::Toml).unwrap()] {
        assert_loop_and_box_refuse(&scenario, 1.0, "outside the certified region", "");
    }
    let designed =
        Scenario::parse(&text(5.0, 2.0), Format::Toml).unwrap().design(&DesignOptions::new(1.0, 200.0, 100.0));
    match designed.unwrap() {
        // The refusal says why nothing certifies, not only "the largest rate is 0".
        Err(refused) => {
            let why = refused.why.as_deref().unwrap_or_default();
            assert!(refused.best_rate == 0.0 && why.contains("outside the certified region"), "{refused:?}");
        }
        // Any gains design returns must give a run that settles.
        Ok(d) => panic!("design claimed gains {:?} for a start no certificate covers", d.gains),
    }
}

#[test]
fn a_configured_h_outside_the_stated_bound_is_refused_by_the_loop_the_box_and_design() {
    // From a review: gravity (its own bound eta1 = 8.09) with a stated bound that leaves it
    // out (scale = 0, or an explicit eta1 = 0.1). The loop certificate said "certified" with
    // the violation only in `violated`, and over a box nothing was checked; the arm falls over.
    use flexarm::scenario::{Format, Scenario};
    use flexarm::stability::design::DesignOptions;
    let base = "segments = 2\nt_end = 5.0\n[target]\nkappa = [[-0.2, -0.1], [-0.2, -0.1]]\n\
                [controller]\nlaw = \"pd-feedforward\"\nk1 = 2.0\nk2 = 1.0\n[h]\nmodel = \"gravity\"\ng = 10.0\n";
    let stated = ["[uncertainty]\nscale = 0.0\n", "[uncertainty]\nclass = \"sum\"\neta1 = 0.1\neta2 = 0.0\n"];
    for (k, uncertainty) in stated.iter().enumerate() {
        for interval in ["", "stiffness = [1.9, 2.1]\n"] {
            let scenario = Scenario::parse(&format!("{base}{uncertainty}{interval}"), Format::Toml).unwrap();
            let case = format!("bound {k}, interval {interval:?}");
            if k == 0 && interval.is_empty() {
                assert!(common::final_distance(&scenario) > 1.0, "the arm falls over: the old verdict was false");
            }
            assert_loop_and_box_refuse(&scenario, 5.0, "outside the stated uncertainty bound", &case);
            let err = scenario.design(&DesignOptions::new(5.0, 200.0, 100.0)).unwrap_err();
            assert_eq!(err.key, "uncertainty", "{case}: {err}");
        }
    }
    // The model's own bound, and a scale >= 1 of it, cover it: certified as before (with
    // gains strong enough for gravity's bound).
    let strong = base.replace("k1 = 2.0\nk2 = 1.0", "k1 = 300.0\nk2 = 30.0");
    for uncertainty in ["", "[uncertainty]\nscale = 1.3\n"] {
        let scenario = Scenario::parse(&format!("{strong}{uncertainty}"), Format::Toml).unwrap();
        let looped = scenario.prepare().unwrap().loop_certifier().unwrap().certify().unwrap();
        assert!(looped.certified && looped.applies_to_configured_loop, "{uncertainty:?}: {:?}", looped.reason);
    }
}

#[test]
fn with_an_explicit_bound_and_an_uncertain_length_the_plants_of_other_lengths_obey_their_cells_bound() {
    // From a review: an explicit bound covering gravity's class over the lengths, but η0 not
    // widened by the shift of h at the target on the other lengths, certified a floor
    // v_inf that the plant of length 0.4 exceeded 27 times. The literal PD law does not
    // depend on the arm, so the scenario run at another length is that plant of the box.
    use flexarm::scenario::{Format, Scenario};
    let text = |length: &str, interval: &str| {
        format!(
            "segments = 1\nt_end = 10.0\n[plant]\ninertia = 0.05\ndamping = 0.5\nelastic = 0.8\nstiffness = 2.0\n\
             length = {length}\n[target]\nkappa = [[1.0, 0.0]]\n[controller]\nlaw = \"pd\"\nk1 = 100.0\nk2 = 10.0\n\
             [h]\nmodel = \"gravity\"\ng = 2.0\n[uncertainty]\nclass = \"sum\"\neta1 = 1.2001\neta2 = 0.0\n{interval}"
        )
    };
    let boxed = Scenario::parse(&text("0.5", "length = [0.4, 0.6]\n"), Format::Toml).unwrap();
    let cert = boxed.prepare().unwrap().robust_certificate().unwrap().unwrap();
    assert!(cert.certified, "{:?}", cert.reason);
    let mut worst = 0.0f64;
    for length in [0.4, 0.6] {
        let cell = cert.cells.iter().find(|c| c.cell["length"][0] <= length && length <= c.cell["length"][1]).unwrap();
        let run = Scenario::parse(&text(&length.to_string(), ""), Format::Toml).unwrap().run().unwrap();
        let traj = run.completed().unwrap();
        let v = |k: usize| -> f64 {
            let (kappa, dkappa) = (traj.kappa(k, 0), traj.dkappa(k, 0));
            (0..2)
                .map(|c| {
                    let z = [kappa[c] - cell.center[0][c], dkappa[c]];
                    let p = cell.p[0][c];
                    z[0] * (p[0][0] * z[0] + p[0][1] * z[1]) + z[1] * (p[1][0] * z[0] + p[1][1] * z[1])
                })
                .sum()
        };
        for k in 0..traj.len() {
            let bound = cell.gain * (-cell.rate * traj.times()[k]).exp() * v(0) + cell.v_inf;
            worst = worst.max(v(k) / bound);
        }
    }
    assert!(worst <= 1.0 + 1e-6, "V exceeded its cell's bound {worst} times");
}

#[test]
fn a_stated_bound_equal_to_the_models_own_up_to_rounding_covers_it() {
    // From a review: gravity on one segment reports eta1 = 1.0000000000000002 g l, so a
    // stated eta1 = g l = 1 was refused as "outside the stated bound".
    use flexarm::scenario::{Format, Scenario};
    let text = "segments = 1\nt_end = 10.0\n[plant]\nlength = 0.5\n[target]\nkappa = [[0.5, 0.0]]\n\
                [controller]\nlaw = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n[h]\nmodel = \"gravity\"\ng = 2.0\n\
                [uncertainty]\nclass = \"sum\"\neta1 = 1.0\neta2 = 0.0\n";
    let prepared = Scenario::parse(text, Format::Toml).unwrap().prepare().unwrap();
    let own = prepared.h.bound(&prepared.arm);
    assert!(own.eta1() > 1.0 && own.eta1() < 1.0 + 1e-15, "the rounding this test is about: {}", own.eta1());
    let c = prepared.loop_certifier().unwrap().certify().unwrap();
    assert!(c.certified && c.violated.is_empty(), "{:?} {:?}", c.reason, c.violated);
}
