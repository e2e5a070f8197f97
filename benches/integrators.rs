//! Criterion benchmarks of the integrators, the Monte Carlo study and the certificates. Ids
//! are stable so results can be tracked over time:
//!
//! - `fig5/<integrator>/<setting>`: one full fig5-bench run (2 segments, `t ∈ [0, 10]`,
//!   from rest) per iteration, integrator driven directly on a [`ClosedLoop`] (fresh
//!   integrator and work space per run, as a user would pay for them), plus
//!   `fig5/simulation-dopri5/rtol1e-6`: the same through [`Simulation`] with output every
//!   0.1 s; `fig5/scenario-fig5-bench`: the built-in scenario `fig5-bench` exactly as
//!   `flexarm simulate` and Python's `flexarm.simulate` run it (its tolerances, 0.01 s
//!   output, the tip of every sample);
//! - `scaling/dopri5/N`: the fig5-bench arm with `N` identical segments, throughput in
//!   segment-steps; `scaling/rk4-gravity/N`: the same plus coupled [`Gravity`], fixed-step
//!   RK4 (`dt = 1e-2`, `t ∈ [0, 1]`, the same 100 steps for every `N`);
//! - `fig5/exponential/rtol1e-6`, `fig5/exponential/rtol1e-10`, `scaling/exponential/N`:
//!   the same for the exponential method; `fig5/exponential/answer1e-6`: at the loosest
//!   tolerance that still reaches the 1e-6 answer (rtol 1e-5, atol 1e-8);
//! - `floor/dopri5-plain/rtol1e-6`, `floor/dopri5-plain/rtol1e-10`,
//!   `floor/dopri5-plain/10000`: the floor for `fig5/dopri5/*` and `scaling/dopri5/10000`, a
//!   plain hand-written Dormand–Prince on the same plant with the same controller
//!   (`benches/floor.rs`); it must take the same steps, which the bench checks first;
//! - `montecarlo/dopri5/10000` (rayon) and `montecarlo/dopri5-serial/10000`: 10 000
//!   perturbed fig5-bench runs with their step-response rows; `montecarlo/exponential/10000`
//!   with the exponential method; `montecarlo/cli/10000`: the dopri5 study through the code
//!   path of `flexarm montecarlo` (scenario, rows formatted as CSV into memory, summary),
//!   without process start-up;
//! - `certify/tight`: the tight certificate of the paper's 2-segment arm at `k1 = 20`,
//!   `k2 = 8`, class `Both` (η1, η2) = (1, 0.3); plus `certify/tight_sum`,
//!   `certify/corrected` and `certify/printed` for comparison; `certify/loop`: the loop
//!   certificate of the `fig5-bench` built-in as configured (linear feedforward, offset);
//!   `certify/loop-sampled`: the loop certificate of the `platform` built-in as configured
//!   (3 segments, 2 ms zero-order hold: the sampled-data certificate); `certify/robust`: the
//!   robust certificate of fig5 (h = 0) over the box ±20 % on EI and c, `I_p` in `[0.04, 0.07]`;
//! - `design/default-box`: `flexarm design` of that scenario at rate 20 (default limits).
//! - `identify/platform-10s`: identification of a 10 s emulated-platform log (`benches/identify.rs`).
//!
//! Run everything with `cargo bench --bench integrators`; one group with
//! `cargo bench --bench integrators -- fig5` (a regex filter). The self dev-dependency
//! enables the `parallel` feature here.

mod floor;
mod identify;

use flexarm::stability::design::DesignOptions;
use std::hint::black_box;
use std::sync::OnceLock;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use flexarm::ClosedLoop;
use flexarm::Simulation;
use flexarm::control::{Controller, PdFeedforward};
use flexarm::integrate::Stats;
use flexarm::integrate::{ExplicitRk, Exponential, Integrator, OdeSolversDopri5, Sdirk4, SemiImplicitEuler};
use flexarm::kinematics::Backbone;
use flexarm::model::UncertaintyBound;
use flexarm::model::{Arm, Gravity, HModel, HSum, SineViscous};
use flexarm::montecarlo::MonteCarlo;
use flexarm::paper::Fig5Bench;
use flexarm::scenario::{IntegratorKind, Scenario};
use flexarm::stability::Certifier;
use flexarm::study::Shard;

const T_END: f64 = Fig5Bench::T_END;

/// The loosest tolerance (on a grid of 1 and 3 per decade, atol = rtol·1e-3) at which the
/// exponential method still reaches the 1e-6 answer of fig5-bench: final κ₁ and the whole
/// trajectory at 0.01 s outputs within 1e-6 (`tests/it/integrators.rs` checks it).
const ANSWER_RTOL: f64 = 1e-5;

/// Gravity strength of the coupled scaling case (upright arm, destabilising).
const GRAVITY: f64 = 0.2;

fn plant(n: usize) -> (Arm, PdFeedforward, SineViscous) {
    let p = Fig5Bench::new(n).expect("n > 0");
    (p.arm().clone(), p.controller().clone(), *p.h_model())
}

/// One run from rest to `t_end` with a fresh copy of `proto` (a fresh integrator: an
/// adaptive one keeps its step size across `init`); returns the final `κ_θ1` and the work
/// counters.
fn run<I: Integrator + Clone>(proto: &I, arm: &Arm, h: &dyn HModel, ctrl: &dyn Controller, t_end: f64) -> (f64, Stats) {
    let mut integ = proto.clone();
    let mut sys = ClosedLoop::new(arm, h, ctrl).expect("dimensions fit");
    integ.init(&mut sys, 0.0, &vec![0.0; arm.state_dim()]).expect("finite start");
    while integ.t() < t_end {
        integ.step(&mut sys, t_end).expect("stable run");
    }
    (integ.y()[0], integ.stats())
}

/// One timed iteration, never inlined: `valgrind --tool=callgrind
/// --toggle-collect='*measured*' <bench binary> --bench '<id>' --profile-time 1` counts the
/// instructions of the timed runs only (not of the set-up), one call per run.
#[inline(never)]
fn measured<R>(f: impl FnOnce() -> R) -> R {
    black_box(f())
}

/// Whether criterion's command line selects benchmark `id`, decided as criterion decides
/// it (the first positional argument as a regex, or the exact id with `--exact`; nothing
/// with `--ignored`). Set-ups that integrate (counting the steps of `scaling/*/100000`,
/// checking the floor against flexarm) run only for benchmarks that will run, so that
/// `cargo bench --bench integrators -- fig5/dopri5` starts at once.
fn selected(id: &str) -> bool {
    enum Filter {
        All,
        Regex(regex::Regex),
        Exact(String),
        None,
    }
    static FILTER: OnceLock<Filter> = OnceLock::new();
    let filter = FILTER.get_or_init(|| {
        // criterion's options that take a value (`--name value`; `--name=value` is one word).
        const VALUED: [&str; 20] = [
            "-c",
            "--color",
            "--colour",
            "-s",
            "--save-baseline",
            "-b",
            "--baseline",
            "--baseline-lenient",
            "--format",
            "--profile-time",
            "--load-baseline",
            "--sample-size",
            "--warm-up-time",
            "--measurement-time",
            "--nresamples",
            "--noise-threshold",
            "--confidence-level",
            "--significance-level",
            "--plotting-backend",
            "--output-format",
        ];
        let args: Vec<String> = std::env::args().skip(1).collect();
        let (mut positional, mut skip) = (None, false);
        for a in &args {
            if std::mem::take(&mut skip) {
                continue;
            }
            if VALUED.contains(&a.as_str()) {
                skip = true;
            } else if !a.starts_with('-') && positional.is_none() {
                positional = Some(a.clone());
            }
        }
        let flag = |f: &str| args.iter().any(|a| a == f);
        match positional {
            _ if flag("--ignored") => Filter::None,
            None => Filter::All,
            Some(f) if flag("--exact") => Filter::Exact(f),
            Some(f) => Filter::Regex(regex::Regex::new(&f).expect("criterion refuses a filter that is no regex")),
        }
    });
    match filter {
        Filter::All => true,
        Filter::Regex(r) => r.is_match(id),
        Filter::Exact(e) => e == id,
        Filter::None => false,
    }
}

fn bench_one<I: Integrator + Clone>(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: &str,
    proto: I,
) {
    let (arm, ctrl, h) = plant(2);
    c.bench_function(id, |b| b.iter(|| measured(|| run(&proto, &arm, &h, &ctrl, T_END))));
}

fn fig5(c: &mut Criterion) {
    let mut g = c.benchmark_group("fig5");
    bench_one(&mut g, "dopri5/rtol1e-6", ExplicitRk::dopri5(1e-6, 1e-9).unwrap());
    bench_one(&mut g, "dopri5/rtol1e-10", ExplicitRk::dopri5(1e-10, 1e-12).unwrap());
    bench_one(&mut g, "exponential/rtol1e-6", Exponential::new(1e-6, 1e-9).unwrap());
    bench_one(&mut g, "exponential/rtol1e-10", Exponential::new(1e-10, 1e-12).unwrap());
    bench_one(&mut g, "exponential/answer1e-6", Exponential::new(ANSWER_RTOL, ANSWER_RTOL * 1e-3).unwrap());
    bench_one(&mut g, "dop853/rtol1e-6", ExplicitRk::dop853(1e-6, 1e-9).unwrap());
    bench_one(&mut g, "dop853/rtol1e-10", ExplicitRk::dop853(1e-10, 1e-12).unwrap());
    bench_one(&mut g, "rk4/dt1e-3", ExplicitRk::rk4(1e-3).unwrap());
    bench_one(&mut g, "dopri5-fixed/dt1e-2", ExplicitRk::dopri5_fixed(1e-2).unwrap());
    bench_one(&mut g, "dop853-fixed/dt1e-2", ExplicitRk::dop853_fixed(1e-2).unwrap());
    bench_one(&mut g, "semi-implicit-euler/dt1e-3", SemiImplicitEuler::new(1e-3).unwrap());
    bench_one(&mut g, "implicit/rtol1e-6", Sdirk4::new(1e-6, 1e-9).unwrap());
    bench_one(&mut g, "adapter-dopri5/rtol1e-6", OdeSolversDopri5::new(1e-6, 1e-9).unwrap());
    let (arm, mut ctrl, h) = plant(2);
    g.bench_function("simulation-dopri5/rtol1e-6", |b| {
        b.iter(|| {
            let traj = Simulation::new(&arm, &h, &mut ctrl)
                .integrator(ExplicitRk::dopri5(1e-6, 1e-9).unwrap())
                .time_span(0.0, T_END)
                .output_interval(0.1)
                .run()
                .expect("stable run")
                .completed()
                .expect("stable run");
            black_box(traj.kappa(traj.len() - 1, 0))
        })
    });
    let scenario = Scenario::built_in("fig5-bench").expect("a built-in");
    g.bench_function("scenario-fig5-bench", |b| {
        b.iter(|| {
            let arm = scenario.prepare().expect("valid").arm;
            let traj = scenario.run().expect("valid").completed().expect("stable run");
            let n2 = 2 * arm.n_segments();
            let tips: Vec<_> = (0..traj.len())
                .map(|k| Backbone::from_flat(&arm, &traj.state(k)[..n2]).map(|b| b.tip().position))
                .collect();
            black_box(tips)
        })
    });
    g.finish();
}

/// `scaling/<id>/N` for the fig5-bench arm with `N` identical segments, throughput in
/// segment-steps.
fn scale_fig5<I: Integrator + Clone>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: &str,
    proto: I,
) {
    for n in [2usize, 100, 1000, 10_000, 100_000] {
        if !selected(&format!("scaling/{id}/{n}")) {
            continue;
        }
        let (arm, ctrl, h) = plant(n);
        // Steps are deterministic: count them once to express throughput per segment-step.
        let (_, stats) = run(&proto, &arm, &h, &ctrl, T_END);
        g.throughput(Throughput::Elements((stats.accepted_steps + stats.rejected_steps) * n as u64));
        g.sample_size(if n >= 10_000 { 10 } else { 30 });
        g.bench_with_input(BenchmarkId::new(id, n), &n, |b, _| {
            b.iter(|| measured(|| run(&proto, &arm, &h, &ctrl, T_END)))
        });
    }
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    scale_fig5(&mut g, "dopri5", ExplicitRk::dopri5(1e-6, 1e-9).unwrap());
    scale_fig5(&mut g, "exponential", Exponential::new(1e-6, 1e-9).unwrap());
    // Coupled gravity (prefix sums over the chain). Its forcing on segment i oscillates
    // ever faster with i (θ_i sums i curvatures), so an adaptive method needs more steps
    // as N grows; fixed-step RK4 over [0, 1] (100 steps for every N) isolates the cost
    // per step, which is what must stay linear in N.
    let proto = ExplicitRk::rk4(1e-2).unwrap();
    for n in [2usize, 100, 1000, 10_000, 100_000] {
        if !selected(&format!("scaling/rk4-gravity/{n}")) {
            continue;
        }
        let (arm, ctrl, sv) = plant(n);
        let h = HSum(sv, Gravity::new(GRAVITY).unwrap());
        let (_, stats) = run(&proto, &arm, &h, &ctrl, 1.0);
        g.throughput(Throughput::Elements(stats.accepted_steps * n as u64));
        g.sample_size(if n >= 10_000 { 10 } else { 30 });
        g.bench_with_input(BenchmarkId::new("rk4-gravity", n), &n, |b, _| {
            b.iter(|| black_box(run(&proto, &arm, &h, &ctrl, 1.0)))
        });
    }
    g.finish();
}

/// fig5-bench with `n` segments as the floor kernel's plain numbers.
fn floor_plant(n: usize) -> floor::Plant {
    let (arm, ctrl, h) = plant(n);
    let seg = arm.segments()[0];
    let law = ctrl.linear_law().expect("PD with feedforward is a linear law");
    let (k1, k2) = law.gains.as_uniform().expect("fig5-bench has uniform gains");
    floor::Plant {
        inverse_inertia: 1.0 / seg.inertia_density(),
        damping: seg.damping(),
        effective_stiffness: seg.effective_stiffness(),
        input_gain: seg.input_gain(),
        two_over_length: 2.0 / seg.length(),
        length: seg.length(),
        k1,
        k2,
        a: h.a(),
        mu: h.mu(),
        target: law.target.to_vec(),
        feedforward: law.feedforward.expect("fig5-bench has a feedforward").to_vec(),
    }
}

fn floor_group(c: &mut Criterion) {
    let mut g = c.benchmark_group("floor");
    for (n, rtol, atol, id) in [
        (2, 1e-6, 1e-9, "dopri5-plain/rtol1e-6"),
        (2, 1e-10, 1e-12, "dopri5-plain/rtol1e-10"),
        (10_000, 1e-6, 1e-9, "dopri5-plain/10000"),
    ] {
        if !selected(&format!("floor/{id}")) {
            continue;
        }
        let p = floor_plant(n);
        // The floor is only a floor if it does flexarm's work: the same steps and, with the
        // same arithmetic in the same order, the same final state to the bit.
        let (arm, ctrl, h) = plant(n);
        let (kappa, stats) = run(&ExplicitRk::dopri5(rtol, atol).unwrap(), &arm, &h, &ctrl, T_END);
        let r = floor::dopri5(&p, rtol, atol, T_END);
        assert_eq!((r.accepted, r.rejected), (stats.accepted_steps, stats.rejected_steps), "{id}: steps");
        assert_eq!(r.evals, stats.rhs_evals, "{id}: evaluations");
        assert_eq!(r.y[0].to_bits(), kappa.to_bits(), "{id}: {} vs {kappa}", r.y[0]);
        if n >= 10_000 {
            g.sample_size(10);
            g.throughput(Throughput::Elements((r.accepted + r.rejected) * n as u64));
        }
        g.bench_function(id, |b| b.iter(|| measured(|| floor::dopri5(black_box(&p), rtol, atol, T_END).y[0])));
    }
    g.finish();
}

fn montecarlo(c: &mut Criterion) {
    let mut g = c.benchmark_group("montecarlo");
    g.sample_size(10);
    let study = MonteCarlo::fig5_bench(10_000, 2024);
    g.bench_function("dopri5/10000", |b| b.iter(|| black_box(study.run_parallel().expect("valid study"))));
    let mut exponential = study.scenario().clone();
    exponential.integrator.method = IntegratorKind::Exponential;
    let exponential = MonteCarlo::new(exponential, 10_000, 2024).expect("valid scenario");
    g.bench_function("exponential/10000", |b| b.iter(|| black_box(exponential.run_parallel().expect("valid study"))));
    g.bench_function("dopri5-serial/10000", |b| b.iter(|| black_box(study.run_serial().expect("valid study"))));
    // What `flexarm montecarlo fig5-bench.toml --runs 10000 --seed 2024` runs, with the
    // scenario at the tolerances above.
    let cli = MonteCarlo::new(study.scenario().clone(), 10_000, 2024).expect("valid scenario");
    g.bench_function("cli/10000", |b| {
        b.iter(|| {
            let mut csv = Vec::with_capacity(10_000 * 200);
            let summary = cli.write_csv(Shard::ALL, None, &mut csv, "bench", || {}).expect("valid study");
            black_box((csv, summary.to_text()))
        })
    });
    g.finish();
}

fn certify(c: &mut Criterion) {
    let arm = Arm::paper(2).expect("valid arm");
    let bound = UncertaintyBound::both(1.0, 0.3).expect("valid bound");
    let certifier = Certifier::with_bound(&arm, 20.0, 8.0, bound).expect("valid gains");
    let sum = certifier.rebound(UncertaintyBound::sum(1.0, 0.3).expect("valid bound"));
    let mut g = c.benchmark_group("certify");
    g.bench_function("tight", |b| b.iter(|| black_box(&certifier).tight().expect("eigen-solver")));
    g.bench_function("tight_sum", |b| b.iter(|| black_box(&sum).tight().expect("eigen-solver")));
    g.bench_function("corrected", |b| b.iter(|| black_box(&certifier).corrected()));
    g.bench_function("printed", |b| b.iter(|| black_box(&certifier).printed()));
    let bench = flexarm::scenario::Scenario::built_in("fig5-bench").expect("built in").prepare().expect("valid");
    let looped = bench.loop_certifier().expect("fits the arm");
    g.bench_function("loop", |b| b.iter(|| black_box(&looped).certify().expect("no solver failure")));
    let platform = flexarm::scenario::Scenario::built_in("platform").expect("built in").prepare().expect("valid");
    let sampled = platform.loop_certifier().expect("fits the arm");
    g.bench_function("loop-sampled", |b| b.iter(|| black_box(&sampled).certify().expect("no solver failure")));
    let boxed = default_box();
    let prepared = boxed.prepare().expect("valid");
    let robust = prepared.robust_certifier().expect("fits the arm");
    g.bench_function("robust", |b| b.iter(|| black_box(&robust).certify().expect("no solver failure")));
    g.finish();
}

/// fig5 (the default arm, h = 0) with ±20 % on EI and c and `I_p` in `[0.04, 0.07]`.
fn default_box() -> flexarm::scenario::Scenario {
    let mut s = flexarm::scenario::Scenario::built_in("fig5").expect("built in");
    s.uncertainty = Some(flexarm::scenario::UncertaintySpec {
        inertia: Some([0.04, 0.07]),
        elastic: Some([0.64, 0.96]),
        stiffness: Some([1.6, 2.4]),
        ..Default::default()
    });
    s
}

fn design(c: &mut Criterion) {
    let boxed = default_box();
    let mut g = c.benchmark_group("design");
    g.sample_size(10);
    g.bench_function("default-box", |b| {
        b.iter(|| black_box(&boxed).design(&DesignOptions::new(20.0, 200.0, 100.0)).expect("valid"))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    targets = fig5, floor_group, scaling, montecarlo, certify, design, identify::identify_group
}
criterion_main!(benches);
