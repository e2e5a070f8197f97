//! Identification from measured runs (`flexarm::identify`): exactness on noise-free data,
//! the errors-in-variables bias against a differentiating estimator, the coverage of the
//! simultaneous box on the emulated rig, and the data-quality refusals.

use flexarm::identify::{self, Excitation, Excited, IdentifyError, Known, Options, Record};
use flexarm::platform::{PlatformConfig, Rig};
use flexarm::prelude::*;
use flexarm::stability::design::DesignOptions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The true `(p1, p2, p3)` of a segment: `c*/I_p`, `b/I_p`, `EI*/I_p`.
fn truth(segment: &Segment) -> [f64; 3] {
    let ip = segment.inertia_density();
    [segment.input_gain() / ip, segment.damping() / ip, segment.effective_stiffness() / ip]
}

fn chirp(seed: u64, sweep: f64) -> Excitation {
    Excitation::Chirp { amplitude: 3.0, band: [0.2, 6.0], sweep, seed }
}

fn law(arm: &Arm) -> PdFeedforward {
    let target = vec![Vector2::new(0.3, -0.2); arm.n_segments()];
    PdFeedforward::linear(arm, 20.0, 2.0, &target).unwrap()
}

/// The exact model (h = 0), a continuous law plus a chirp, no sensor, lag or hold.
fn exact_run(arm: &Arm, t_end: f64, dt: f64) -> Record {
    let mut experiment = Excited::new(law(arm), chirp(7, t_end)).unwrap();
    let run = Simulation::new(arm, &NoH, &mut experiment)
        .integrator(ExplicitRk::dop853(1e-12, 1e-14).unwrap())
        .time_span(0.0, t_end)
        .output_interval(dt)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    Record::from_trajectory(&run)
}

/// `law` plus a constant torque per component: one PRBS bit of an experiment, held.
struct Held<'a> {
    law: &'a PdFeedforward,
    tau: Vec<f64>,
}

impl Controller for Held<'_> {
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        self.law.torque(t, kappa, dkappa, state, tau);
        tau.iter_mut().zip(&self.tau).for_each(|(t, held)| *t += held);
    }
}

#[test]
fn a_prbs_experiment_equals_its_bits_integrated_one_by_one_and_dop853_at_1e_13_completes_it() {
    // The reference integrates each bit interval [kT, (k+1)T] on its own, with that bit's
    // torques held, from the previous interval's end: no jump inside any run.
    let arm = Arm::paper(2).unwrap();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let prbs = Excitation::Prbs { amplitude: 1.0, band: [0.0, 20.0], seed: 3 };
    let bit = prbs.bit_period().unwrap();
    let bits = 40;
    let mut experiment = Excited::new(law(&arm), prbs).unwrap();
    let run = Simulation::new(&arm, &h, &mut experiment)
        .integrator(ExplicitRk::dop853(1e-13, 1e-15).unwrap())
        .time_span(0.0, bits as f64 * bit)
        .output_interval(bit)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let pd = law(&arm);
    let mut state = ArmState::at_rest(2);
    let mut worst: f64 = 0.0;
    for k in 0..bits {
        let tau = (0..4).map(|j| prbs.value(j, (k as f64 + 0.5) * bit)).collect();
        let mut held = Held { law: &pd, tau };
        let piece = Simulation::new(&arm, &h, &mut held)
            .integrator(ExplicitRk::dop853(1e-13, 1e-15).unwrap())
            .time_span(k as f64 * bit, (k + 1) as f64 * bit)
            .output_interval(bit)
            .initial_state(state)
            .run()
            .unwrap()
            .completed()
            .unwrap();
        state = piece.final_state().unwrap();
        let deviation = state.as_slice().iter().zip(run.state(k + 1)).map(|(a, b)| (a - b).abs());
        worst = deviation.fold(worst, f64::max);
    }
    eprintln!("worst {worst:e}, {:?}", run.stats());
    assert!(worst < 1e-11, "{worst:e}");
    // fig5-bench with a PRBS over 10 s: dop853 at rtol 1e-13 cut its steps down to the
    // 90th bit's jump until they underflowed.
    let mut s = flexarm::scenario::Scenario::built_in("fig5-bench").unwrap();
    s.integrator.method = flexarm::scenario::IntegratorKind::Dop853;
    (s.integrator.rtol, s.integrator.atol) = (1e-13, 1e-15);
    s.excitation = Some(flexarm::scenario::ExcitationSpec {
        signal: flexarm::scenario::Signal::Prbs,
        amplitude: 1.0,
        band: [0.0, 20.0],
        seed: 0,
        sweep: None,
    });
    let outcome = s.run().unwrap().outcome;
    assert!(outcome.is_completed(), "{outcome:?}");
}

#[test]
fn from_any_start_each_prbs_interval_applies_the_bit_holding_at_its_start_and_the_latch_ends_with_it() {
    // The recorded torque minus the PD law's at each interval's midpoint is the PRBS bit
    // that `value` gives just after the interval's start, from t0 = 0 and from t0 half a
    // bit off every bit's start (every instant then sits halfway between two starts).
    let arm = Arm::paper(2).unwrap();
    let prbs = Excitation::Prbs { amplitude: 1.0, band: [0.0, 20.0], seed: 3 };
    let bit = prbs.bit_period().unwrap();
    let pd = law(&arm);
    for t0 in [0.0, 0.5 * bit, 0.3 * bit] {
        let mut experiment = Excited::new(law(&arm), prbs).unwrap();
        let run = Simulation::new(&arm, &NoH, &mut experiment)
            .integrator(ExplicitRk::dopri5(1e-8, 1e-10).unwrap())
            .time_span(t0, t0 + 400.0 * bit)
            .output_interval(0.5 * bit)
            .run()
            .unwrap()
            .completed()
            .unwrap();
        let mut wrong = 0;
        for k in 0..400 {
            let (start, mid) = (t0 + k as f64 * bit, 2 * k + 1);
            let y = run.state(mid);
            let mut tau = [0.0; 4];
            pd.torque(run.times()[mid], &y[..4], &y[4..8], &[], &mut tau);
            for (j, &t) in tau.iter().enumerate() {
                let applied = run.torque(mid, j / 2)[j % 2] - t;
                wrong += usize::from((applied - prbs.value(j, start + 1e-6 * bit)).abs() > 1e-12);
            }
        }
        assert_eq!(wrong, 0, "t0 = {t0}");
        // After the run, outside the last interval, the wrapper is the signal of `value`.
        let fresh = Excited::new(law(&arm), prbs).unwrap();
        for k in 0..399 {
            let t = (k as f64 + 0.5) * bit;
            let (mut used, mut new) = ([0.0; 4], [0.0; 4]);
            experiment.torque(t, &[0.1; 4], &[0.0; 4], &[], &mut used);
            fresh.torque(t, &[0.1; 4], &[0.0; 4], &[], &mut new);
            assert_eq!(used, new, "t0 = {t0}, t = {t}");
        }
    }
}

/// A law that switches a constant torque `0.05·round(t / 0.1)` every 0.1 s itself.
struct Stairs {
    level: f64,
}

impl Controller for Stairs {
    fn torque(&self, _: f64, _: &[f64], _: &[f64], _: &[f64], tau: &mut [f64]) {
        tau.fill(self.level);
    }
    fn switch_period(&self) -> Option<f64> {
        Some(0.1)
    }
    fn switch(&mut self, t: f64) {
        self.level = 0.05 * (t / 0.1).round();
    }
}

#[test]
fn a_prbs_around_a_law_with_switches_of_its_own_leaves_them_to_it() {
    let arm = Arm::paper(1).unwrap();
    let final_kappa = |law: &mut dyn Controller| {
        let run = Simulation::new(&arm, &NoH, law).time_span(0.0, 1.0).run().unwrap().completed().unwrap();
        run.kappa(run.len() - 1, 0)
    };
    let alone = final_kappa(&mut Stairs { level: 0.0 });
    let prbs = Excitation::Prbs { amplitude: 1e-9, band: [0.0, 20.0], seed: 3 };
    let wrapped = final_kappa(&mut Excited::new(Stairs { level: 0.0 }, prbs).unwrap());
    assert!(alone.x > 0.01, "the stairs move the arm: {alone:?}");
    assert!((wrapped - alone).abs().max() < 1e-6, "{wrapped:?} against {alone:?}");
}

/// One experiment on the emulated rig (noise, quantisation, ZOH, motor lag, saturation):
/// what its logs hold.
fn rig_run(arm: &Arm, config: PlatformConfig, excitation: Excitation, t_end: f64) -> Record {
    let experiment = Excited::new(law(arm), excitation).unwrap();
    let mut rig = Rig::new(arm, &experiment, config).unwrap();
    let run = Simulation::new(arm, &NoH, &mut rig)
        .time_span(0.0, t_end)
        .output_interval(config.sample_period)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    Record::from_rig(&run, rig.samples()).unwrap()
}

/// A random plant around the default one.
fn random_arm(rng: &mut ChaCha8Rng, n: usize) -> Arm {
    let segments = (0..n)
        .map(|_| {
            Segment::new(SegmentParams {
                inertia_density: rng.random_range(0.03..0.08),
                damping: rng.random_range(0.2..0.8),
                elastic: rng.random_range(0.5..1.2),
                stiffness: rng.random_range(1.5..3.0),
                length: rng.random_range(0.4..0.6),
            })
            .unwrap()
        })
        .collect();
    Arm::new(segments).unwrap()
}

/// `I_p` and `l` of every segment of `arm`, as a user measures them.
fn measured(arm: &Arm) -> Vec<Known> {
    arm.segments().iter().map(|s| Known { inertia: s.inertia_density(), length: s.length() }).collect()
}

/// A random two-segment plant, an exact-model run of it sampled every 1 ms, and its
/// identification with the measured `I_p` and `l`.
fn exact_identification() -> (Arm, Record, identify::Identification) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let arm = random_arm(&mut rng, 2);
    let record = exact_run(&arm, 10.0, 1e-3);
    let fit = identify::identify(&record, &Options { known: measured(&arm), ..Options::default() }).unwrap();
    (arm, record, fit)
}

#[test]
fn noise_free_exact_model_data_give_the_true_coefficients_to_1e6() {
    let (arm, _, fit) = exact_identification();
    for (i, s) in arm.segments().iter().enumerate() {
        let e = fit.estimates[i];
        for (got, want) in [e.p1, e.p2, e.p3].into_iter().zip(truth(s)) {
            assert!((got - want).abs() <= 1e-6 * want.abs(), "segment {i}: {got} vs {want}");
        }
        let p = e.physical.unwrap();
        for (got, want) in [(p.damping, s.damping()), (p.stiffness, s.stiffness()), (p.elastic, s.elastic())] {
            assert!((got - want).abs() <= 1e-6 * want.abs(), "segment {i}: {got} vs {want}");
        }
    }
}

/// Plain least squares on `κ̈ = p1 τ − p2 κ̇ − p3 κ` with `κ̈` from central differences of
/// the measured curvature and `κ̇` the rig's rate estimate: the errors-in-variables
/// baseline the modulating-function estimator is compared with.
fn differentiating_estimate(record: &Record) -> [f64; 3] {
    let (kappa, dkappa, tau) = (|j| record.column(0, j), |j| record.column(1, j), |j| record.column(2, j));
    let t = record.times();
    let (mut xtx, mut xty) = (nalgebra::Matrix3::<f64>::zeros(), nalgebra::Vector3::<f64>::zeros());
    for j in 0..2 {
        for k in 1..t.len() - 1 {
            let h = t[k + 1] - t[k];
            let acc = (kappa(j)[k + 1] - 2.0 * kappa(j)[k] + kappa(j)[k - 1]) / (h * h);
            let x = nalgebra::Vector3::new(tau(j)[k], -dkappa(j)[k], -kappa(j)[k]);
            xtx += x * x.transpose();
            xty += x * acc;
        }
    }
    let p = xtx.try_inverse().unwrap() * xty;
    [p[0], p[1], p[2]]
}

#[test]
fn errors_in_variables_bias_shrinks_from_differentiating_to_modulating_estimates() {
    let arm = Arm::paper(1).unwrap();
    let want = truth(&arm.segments()[0]);
    let record = rig_run(&arm, PlatformConfig { seed: 11, ..PlatformConfig::default() }, chirp(5, 20.0), 20.0);
    let naive = differentiating_estimate(&record);
    let fit = identify::identify(&record, &Options::default()).unwrap();
    let ours = [fit.estimates[0].p1, fit.estimates[0].p2, fit.estimates[0].p3];
    let relative = |p: [f64; 3]| -> f64 { (0..3).map(|c| ((p[c] - want[c]) / want[c]).abs()).fold(0.0, f64::max) };
    eprintln!(
        "true {want:?}\ndifferentiating {naive:?} (worst relative error {:.3})\nmodulating {ours:?} ({:.4})",
        relative(naive),
        relative(ours)
    );
    assert!(relative(naive) > 0.2, "the differentiating estimator should be visibly biased: {}", relative(naive));
    assert!(relative(ours) < 0.05 && relative(ours) < relative(naive) / 10.0, "{}", relative(ours));
}

/// The seeded experiments of the coverage study: a random true one-segment plant on the
/// emulated rig with a chirp, `t_end` long, and its log. Experiment `e` is the same in
/// every study that uses `seed`.
fn seeded_experiments(experiments: usize, t_end: f64, seed: u64) -> Vec<(Arm, Record)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..experiments)
        .map(|e| {
            let arm = random_arm(&mut rng, 1);
            let config = PlatformConfig { seed: seed ^ (e as u64 + 1), ..PlatformConfig::default() };
            let record = rig_run(&arm, config, chirp(e as u64, t_end.min(10.0)), t_end);
            (arm, record)
        })
        .collect()
}

/// What the coverage study measures.
struct Coverage {
    /// Experiments whose box holds every true coefficient.
    all: usize,
    /// Per coefficient `p1, p2, p3`, how often its interval holds it.
    each: [usize; 3],
    /// Per experiment, the relative width of the `p3` interval.
    widths: Vec<f64>,
    /// Per experiment, the largest `|centre − truth| / half-width` over the coefficients.
    offsets: Vec<f64>,
}

/// The coverage study over [`seeded_experiments`].
fn coverage(experiments: usize, t_end: f64, seed: u64) -> Coverage {
    let mut c = Coverage { all: 0, each: [0; 3], widths: Vec::new(), offsets: Vec::new() };
    for (arm, record) in seeded_experiments(experiments, t_end, seed) {
        let fit = identify::identify(&record, &Options::default()).unwrap();
        let want = truth(&arm.segments()[0]);
        let b = fit.bounds[0];
        let intervals = [b.p1, b.p2, b.p3];
        let inside: Vec<bool> = intervals.iter().zip(want).map(|(r, w)| r[0] <= w && w <= r[1]).collect();
        for k in 0..3 {
            c.each[k] += inside[k] as usize;
        }
        c.all += inside.iter().all(|&x| x) as usize;
        c.widths.push((b.p3[1] - b.p3[0]) / want[2]);
        let offset = intervals
            .iter()
            .zip(want)
            .map(|(r, w)| (0.5 * (r[0] + r[1]) - w).abs() / (0.5 * (r[1] - r[0])))
            .fold(0.0, f64::max);
        c.offsets.push(offset);
    }
    c
}

/// The log-log slope of `ys` against `xs` (least squares).
fn log_log_slope(xs: &[f64], ys: &[f64]) -> f64 {
    let (lx, ly): (Vec<f64>, Vec<f64>) = xs.iter().zip(ys).map(|(x, y)| (x.ln(), y.ln())).unzip();
    let n = lx.len() as f64;
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum::<f64>()
        / lx.iter().map(|x| (x - mx) * (x - mx)).sum::<f64>()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn experiments() -> usize {
    std::env::var("FLEXARM_IDENTIFY_EXPERIMENTS").ok().and_then(|v| v.parse().ok()).unwrap_or(200)
}

#[test]
fn simultaneous_box_at_095_covers_all_true_coefficients_in_at_least_93_percent() {
    let n = experiments();
    let Coverage { all, each, .. } = coverage(n, 10.0, 2026);
    eprintln!(
        "coverage over {n} experiments: all {all} ({:.1}%), p1 {} p2 {} p3 {}",
        100.0 * all as f64 / n as f64,
        each[0],
        each[1],
        each[2]
    );
    assert!(all as f64 >= 0.93 * n as f64, "{all} of {n}");
}

#[test]
fn box_width_shrinks_as_one_over_sqrt_duration_without_centre_drift() {
    let durations = [5.0, 10.0, 20.0, 40.0];
    let (mut mean_widths, mut mean_offsets) = (Vec::new(), Vec::new());
    for &t_end in &durations {
        let c = coverage(8, t_end, 99);
        mean_widths.push(mean(&c.widths));
        mean_offsets.push(mean(&c.offsets));
    }
    let slope = log_log_slope(&durations, &mean_widths);
    eprintln!(
        "relative p3 box widths {mean_widths:?}, mean worst |centre - truth| / half-width {mean_offsets:?} \
         over durations {durations:?}: width log-log slope {slope:.3}"
    );
    assert!((-0.7..=-0.35).contains(&slope), "slope {slope}");
    // A bias (a centre that drifts from the truth) stays while the half-width falls as
    // 1/√T, so its share of the half-width would grow as √T: 2.8× from 5 s to 40 s. Without
    // one the share is the noise's, the same at every duration and well inside the box.
    let drift = log_log_slope(&durations, &mean_offsets);
    assert!(drift < 0.2, "|centre - truth| / half-width grows with duration: {mean_offsets:?}, slope {drift}");
    assert!(mean_offsets.iter().all(|&o| o < 0.7), "{mean_offsets:?}");
}

/// A one-segment record of `n` samples every 2 ms with the given torque.
/// Columns per component.
type Columns = Vec<Vec<f64>>;

fn synthetic(n: usize, tau: impl Fn(f64) -> f64) -> (Vec<f64>, Columns, Columns, Columns) {
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 2e-3).collect();
    let kappa = vec![t.iter().map(|t| (3.0 * t).sin()).collect(), t.iter().map(|t| (2.0 * t).cos()).collect()];
    let dkappa =
        vec![t.iter().map(|t| 3.0 * (3.0 * t).cos()).collect(), t.iter().map(|t| -2.0 * (2.0 * t).sin()).collect()];
    let torque = vec![t.iter().map(|&t| tau(t)).collect(), t.iter().map(|&t| tau(t + 1.0)).collect()];
    (t, kappa, dkappa, torque)
}

#[test]
fn constant_torque_is_refused_naming_the_column_and_the_remedy() {
    let (t, k, d, tau) = synthetic(5000, |_| 1.5);
    let err = identify::identify(&Record::new(t, k, d, tau).unwrap(), &Options::default()).unwrap_err();
    assert!(matches!(&err, IdentifyError::ConstantTorque { column, .. } if column == "tau_theta_1"), "{err}");
    assert!(err.to_string().contains("[excitation]"), "{err}");
}

#[test]
fn too_short_runs_are_refused_with_the_duration_to_record() {
    let (t, k, d, tau) = synthetic(400, |t| t.sin());
    let err = identify::identify(&Record::new(t, k, d, tau).unwrap(), &Options::default()).unwrap_err();
    assert!(matches!(err, IdentifyError::TooShort(ref m) if m.contains("record at least")), "{err}");
}

#[test]
fn plain_feedback_without_excitation_is_refused_as_ill_conditioned() {
    let arm = Arm::paper(1).unwrap();
    let target = [Vector2::new(0.0, 0.0)];
    let pd = PdFeedforward::linear(&arm, 20.0, 2.0, &target).unwrap();
    let initial = ArmState::from_kappa(&[Vector2::new(0.3, -0.2)]).unwrap();
    let mut pd = pd;
    let run = Simulation::new(&arm, &NoH, &mut pd)
        .time_span(0.0, 10.0)
        .output_interval(2e-3)
        .initial_state(initial)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let err = identify::identify(&Record::from_trajectory(&run), &Options::default()).unwrap_err();
    assert!(matches!(err, IdentifyError::IllConditioned { segment: 0, .. }), "{err}");
}

#[test]
fn non_finite_values_and_non_monotone_time_are_refused_naming_column_and_row() {
    let (t, mut k, d, tau) = synthetic(100, |t| t.sin());
    k[1][42] = f64::NAN;
    let err = Record::new(t.clone(), k, d.clone(), tau.clone()).unwrap_err();
    assert!(matches!(&err, IdentifyError::NotFinite { column, row: 42, .. } if column == "kappa_q_1"), "{err}");
    let (mut t2, k2, _, _) = synthetic(100, |t| t.sin());
    t2[17] = t2[16];
    let err = Record::new(t2, k2, d, tau).unwrap_err();
    assert!(matches!(err, IdentifyError::NonMonotoneTime { row: 17, .. }), "{err}");
}

/// The CSV of an excited exact-model run of `arm`, as `simulate` writes it.
fn run_csv(arm: &Arm, t_end: f64) -> String {
    let mut experiment = Excited::new(law(arm), chirp(7, t_end)).unwrap();
    let run = Simulation::new(arm, &NoH, &mut experiment)
        .integrator(ExplicitRk::dop853(1e-12, 1e-14).unwrap())
        .time_span(0.0, t_end)
        .output_interval(2e-3)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let mut out = Vec::new();
    flexarm::csv::write(arm, &run, &mut out).unwrap();
    String::from_utf8(out).unwrap()
}

fn scratch(name: &str, contents: &str) -> std::path::PathBuf {
    crate::common::scratch_file("identify", name, contents)
}

fn cli(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_flexarm")).args(args).output().unwrap()
}

fn assert_refused(args: &[&str], needles: &[&str]) {
    let o = cli(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

#[test]
fn cli_identify_json_recovers_the_true_plant_and_out_writes_it_as_the_plant() {
    let arm = Arm::paper(1).unwrap();
    let path = scratch("exact.csv", &run_csv(&arm, 10.0));
    let out = path.with_file_name("identified.toml");
    let o = cli(&[
        "identify",
        path.to_str().unwrap(),
        "--segments",
        "1",
        "--length",
        "0.5",
        "--inertia",
        "0.05",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["estimates", "box", "confidence", "condition_number", "effective_sample_count", "eta"] {
        assert!(v.get(key).is_some(), "no {key}");
    }
    let s = arm.segments()[0];
    for (key, want) in [("damping", s.damping()), ("stiffness", s.stiffness()), ("elastic", s.elastic())] {
        let got = v["estimates"][0][key].as_f64().unwrap();
        assert!((got - want).abs() < 1e-5 * want, "{key}: {got} vs {want}");
        let r = &v["box"][0][key];
        assert!(r[0].as_f64().unwrap() <= got && got <= r[1].as_f64().unwrap(), "{key}: {r}");
    }
    let scenario = std::fs::read_to_string(&out).unwrap();
    let plant = scenario.split("\n[plant]\n").nth(1).unwrap();
    let stiffness: f64 = plant.lines().find_map(|l| l.strip_prefix("stiffness = ")).unwrap().trim().parse().unwrap();
    assert!((stiffness - 2.0).abs() < 1e-5, "{scenario}");
    assert!(scenario.contains("segments = 1\n") && scenario.contains("[uncertainty]"), "{scenario}");
    assert!(scenario.contains("class = \"component-sum\""), "{scenario}");
}

#[test]
fn cli_identify_refuses_bad_runs_naming_the_column_or_line() {
    let arm = Arm::paper(1).unwrap();
    let csv = run_csv(&arm, 4.0);
    let header = csv.lines().next().unwrap().to_owned();
    // No τ columns.
    let no_tau: String = csv
        .lines()
        .map(|l| {
            l.split(',').enumerate().filter(|(i, _)| !(5..=6).contains(i)).map(|(_, c)| c).collect::<Vec<_>>().join(",")
                + "\n"
        })
        .collect();
    let p = scratch("no-tau.csv", &no_tau);
    assert_refused(&["identify", p.to_str().unwrap(), "--segments", "1"], &["no column tau_theta_1"]);
    // A NaN row.
    let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[10].split(',').map(str::to_owned).collect();
    cells[2] = "NaN".into();
    lines[10] = cells.join(",");
    let p = scratch("nan.csv", &(lines.join("\n") + "\n"));
    assert_refused(
        &["identify", p.to_str().unwrap(), "--segments", "1"],
        &["line 11", "column kappa_q_1", "not finite"],
    );
    // Non-monotone t.
    let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
    lines.swap(20, 21);
    let p = scratch("order.csv", &(lines.join("\n") + "\n"));
    assert_refused(&["identify", p.to_str().unwrap(), "--segments", "1"], &["line 22", "column t"]);
    // Too short.
    let short: String = csv.lines().take(200).map(|l| l.to_owned() + "\n").collect();
    let p = scratch("short.csv", &short);
    assert_refused(&["identify", p.to_str().unwrap(), "--segments", "1"], &["record at least"]);
    // Constant excitation.
    let constant: String = std::iter::once(header.clone() + "\n")
        .chain(csv.lines().skip(1).map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c[5] = "1.5";
            c[6] = "-0.5";
            c.join(",") + "\n"
        }))
        .collect();
    let p = scratch("constant.csv", &constant);
    assert_refused(
        &["identify", p.to_str().unwrap(), "--segments", "1"],
        &["column tau_theta_1", "constant", "[excitation]"],
    );
}

/// A one-segment identification experiment as a scenario: a non-default plant, a PD law
/// and `excitation` (the `[excitation]` table's body), logged every 2 ms for 10 s.
fn experiment_scenario(excitation: &str) -> String {
    format!(
        "segments = 1\nt_end = 10.0\noutput_dt = 0.002\n\
         [plant]\ninertia = 0.06\ndamping = 0.4\nelastic = 0.9\nstiffness = 2.4\nlength = 0.45\n\
         [target]\nkappa = [[0.3, -0.2]]\n\
         [controller]\nlaw = \"pd-feedforward\"\nfeedforward = \"linear\"\nk1 = 20.0\nk2 = 2.0\n\
         [uncertainty]\nstiffness = [2.2, 2.6]\n\
         [excitation]\n{excitation}"
    )
}

const CHIRP: &str = "signal = \"chirp\"\namplitude = 3.0\nband = [0.2, 6.0]\nseed = 7\n";

#[test]
fn excitation_keys_are_refused_with_one_line_naming_the_key() {
    for (table, key) in [
        ("signal = \"sine\"\namplitude = 3.0\nband = [0.2, 6.0]\n", "excitation.signal"),
        ("signal = \"chirp\"\namplitude = 0.0\nband = [0.2, 6.0]\n", "excitation.amplitude"),
        ("signal = \"chirp\"\namplitude = 3.0\nband = [6.0, 0.2]\n", "excitation.band"),
        ("signal = \"chirp\"\namplitude = 3.0\nband = [-1.0, 2.0]\n", "excitation.band"),
        ("signal = \"chirp\"\namplitude = 3.0\nband = [0.2]\n", "excitation.band"),
        ("signal = \"chirp\"\namplitude = 3.0\nband = [0.2, 6.0]\nseed = -3\n", "excitation.seed"),
        ("signal = \"chirp\"\namplitude = 3.0\nband = [0.2, 6.0]\nsweep = 0.0\n", "excitation.sweep"),
        ("signal = \"prbs\"\namplitude = 3.0\nband = [0.2, 6.0]\nsweep = 2.0\n", "excitation.sweep"),
        ("signal = \"prbs\"\namplitude = 3.0\nband = [0.2, 6.0]\nrate = 2.0\n", "excitation.rate"),
        ("signal = \"prbs\"\nband = [0.2, 6.0]\n", "amplitude"),
        // More PRBS bits, each a restart of the integrator, than a run may take.
        ("signal = \"prbs\"\namplitude = 1.0\nband = [0.0, 1e9]\n", "excitation.band"),
        ("signal = \"prbs\"\namplitude = 1.0\nband = [0.0, 1.7e308]\n", "excitation.band"),
    ] {
        let path = scratch("bad-excitation.toml", &experiment_scenario(table));
        assert_refused(&["simulate", path.to_str().unwrap(), "--quiet"], &[key]);
    }
}

/// The true `(p1, p2, p3)` of [`experiment_scenario`]'s plant, from eqs. (4)–(5) by hand:
/// `c* = l c/EI`, `EI* = EI/l − (l/2) c`.
fn experiment_truth() -> [f64; 3] {
    let (ip, b, c, ei, l) = (0.06, 0.4, 0.9, 2.4, 0.45);
    [l * c / ei / ip, b / ip, (ei / l - 0.5 * l * c) / ip]
}

#[test]
fn simulate_csv_of_an_excitation_scenario_identifies_the_scenario_plant_within_its_box() {
    let dir = scratch("experiment.toml", &experiment_scenario(CHIRP));
    let csv = dir.with_file_name("experiment.csv");
    let o = cli(&["simulate", dir.to_str().unwrap(), "--quiet", "--out", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let identify_json = |path: &std::path::Path| -> serde_json::Value {
        let o = cli(&["identify", path.to_str().unwrap(), "--segments", "1", "--json"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let want = experiment_truth();
    // The CSV as written: exact-model data, so the estimates are the plant's to the
    // integrator's error (the box then measures only that error, so it is not asserted).
    let v = identify_json(&csv);
    for (c, key) in ["p1", "p2", "p3"].iter().enumerate() {
        let got = v["estimates"][0][key].as_f64().unwrap();
        assert!((got - want[c]).abs() < 1e-5 * want[c], "{key}: {got} vs {}", want[c]);
    }
    // The same log read through a sensor: Gaussian noise (σ = 2e-3 1/m) on the curvature
    // columns. The box now has noise to cover, and holds the plant's coefficients.
    for seed in [1, 2, 3] {
        let v = identify_json(&scratch(&format!("noisy-{seed}.csv"), &with_sensor_noise(&text, seed)));
        for (c, key) in ["p1", "p2", "p3"].iter().enumerate() {
            let r = &v["box"][0][key];
            let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
            assert!(lo <= want[c] && want[c] <= hi, "seed {seed}, {key}: {} not in [{lo}, {hi}]", want[c]);
            assert!(hi - lo < 0.05 * want[c], "seed {seed}, {key}: box [{lo}, {hi}] is not informative");
        }
    }
}

/// A `simulate` CSV with Gaussian noise (σ = 2e-3 1/m, seeded) added to its curvature
/// columns, as a curvature sensor would read them.
fn with_sensor_noise(csv: &str, seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let noisy_columns: Vec<usize> = (0..header.len()).filter(|&c| header[c].starts_with("kappa_")).collect();
    let mut noisy = csv.lines().next().unwrap().to_owned() + "\n";
    for line in csv.lines().skip(1) {
        let mut cells: Vec<String> = line.split(',').map(str::to_owned).collect();
        for &c in &noisy_columns {
            let (u1, u2): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random());
            let gauss = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            cells[c] = (cells[c].parse::<f64>().unwrap() + 2e-3 * gauss).to_string();
        }
        noisy += &(cells.join(",") + "\n");
    }
    noisy
}

#[test]
fn identify_out_feeds_design_directly_with_the_default_and_an_experiment_template() {
    let scenario = scratch("design-experiment.toml", &experiment_scenario(CHIRP));
    let csv = scenario.with_file_name("design-experiment.csv");
    let o = cli(&["simulate", scenario.to_str().unwrap(), "--quiet", "--out", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let noisy = scratch("design-noisy.csv", &with_sensor_noise(&std::fs::read_to_string(&csv).unwrap(), 4));
    for template in [None, Some(scenario.to_str().unwrap())] {
        let out = noisy.with_file_name("design-identified.toml");
        let mut args =
            vec!["identify", noisy.to_str().unwrap(), "--segments", "1", "--length", "0.45", "--inertia", "0.06"];
        args.extend(["--out", out.to_str().unwrap()]);
        if let Some(t) = template {
            args.extend(["--template", t]);
        }
        let o = cli(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let written = std::fs::read_to_string(&out).unwrap();
        assert!(!written.contains("[excitation]"), "{written}");
        for rate in ["5", "500"] {
            let o = cli(&["design", out.to_str().unwrap(), "--rate", rate, "--json"]);
            let err = String::from_utf8_lossy(&o.stderr);
            match o.status.code() {
                Some(0) => {
                    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
                    let reached = v["rate"].as_f64().unwrap();
                    assert!(reached >= rate.parse::<f64>().unwrap() && v["k1"].is_array(), "{v}");
                }
                Some(2) => assert!(err.contains("the largest certifiable rate is"), "template {template:?}: {err}"),
                other => panic!("template {template:?}, rate {rate}: exit {other:?}: {err}"),
            }
        }
        // Rate 5 is reachable for this box; rate 500 is not.
        assert!(cli(&["design", out.to_str().unwrap(), "--rate", "5", "--json"]).status.success());
    }
}

#[test]
fn certify_does_not_certify_a_loop_with_an_excitation() {
    let path = scratch("excited.toml", &experiment_scenario(CHIRP));
    let o = cli(&["certify", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["loop"]["certified"], false, "{v}");
    assert!(v["loop"]["reason"].as_str().unwrap().contains("[excitation]"), "{v}");
    for check in ["printed", "corrected", "tight"] {
        assert_eq!(v[check]["applies_to_configured_loop"], false, "{check}: {v}");
        assert!(v[check]["violated"].as_array().unwrap().iter().any(|x| x == "PD law (eq. 15)"), "{check}: {v}");
    }
    assert_eq!(v["robust"]["certified"], false, "{v}");
    // The same loop without the experiment certifies: the refusal is the excitation's.
    let plain = experiment_scenario(CHIRP).split("[excitation]").next().unwrap().to_owned();
    let path = scratch("plain.toml", &plain);
    let o = cli(&["certify", path.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["loop"]["certified"], true, "{v}");
    assert_eq!(v["tight"]["applies_to_configured_loop"], true, "{v}");
}

/// The rate the end-to-end study asks `design` for, 1/s: reached for the typical identified
/// box (k1 near 0, k2 near 4 reach about 17 on the study's plants).
const DESIGN_RATE: f64 = 5.0;

/// One end-to-end experiment: identify the log with the true `I_p` and `l` (what a user
/// measures), design gains for the identified box at [`DESIGN_RATE`] (the default template:
/// `fig5`'s target, PD with the model feedforward on the identified plant), and simulate the
/// TRUE plant's loop with them from a state inside the range the data visited; the bound of
/// the robust certificate's cell that holds the true plant (the nearest cell when the box
/// misses it) is checked along the run.
enum EndToEnd {
    /// The bound held along the run; `true` when the true plant was inside the box.
    Held(bool),
    /// The bound failed along the run: the largest `V(t) / bound(t)`.
    Violated(f64, bool),
    /// `design` found no gains at the rate: the largest certifiable rate.
    Refused(f64),
}

fn end_to_end(arm: &Arm, record: &Record, e: usize) -> EndToEnd {
    use flexarm::scenario::Scenario;
    let segment = arm.segments()[0];
    let fit = identify::identify(record, &Options { known: measured(arm), ..Options::default() }).unwrap();
    let mut template = Scenario::built_in("fig5").unwrap();
    template.segments = 1;
    template.target.kappa.truncate(1);
    let identified = Scenario::identified(&template, &fit).unwrap();
    let design = match identified.design(&DesignOptions::new(DESIGN_RATE, 200.0, 100.0)).unwrap() {
        Ok(d) => d,
        Err(refusal) => return EndToEnd::Refused(refusal.best_rate),
    };
    let cert = &design.certificate;
    assert!(cert.certified && cert.rate >= DESIGN_RATE, "experiment {e}: {cert:?}");
    // The cell of the true plant, by the normalised distance to it (0 inside).
    let true_plant =
        [("damping", segment.damping()), ("elastic", segment.elastic()), ("stiffness", segment.stiffness())];
    let distance = |cell: &flexarm::stability::RobustCell| -> f64 {
        true_plant
            .iter()
            .filter_map(|(key, v)| cell.cell.get(*key).map(|r| (r, v)))
            .map(|(r, v)| ((r[0] - v).max(v - r[1]).max(0.0)) / (r[1] - r[0]).max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max)
    };
    let cell = cert.cells.iter().min_by(|a, b| distance(a).total_cmp(&distance(b))).unwrap();
    let inside = distance(cell) == 0.0;
    // The designed law (feedforward from the identified plant) on the true plant, h = 0.
    let prepared = identified.with_gains(design.k1, design.k2).prepare().unwrap();
    let mut law = prepared.controller;
    let mut rng = ChaCha8Rng::seed_from_u64(77 + e as u64);
    let range = |kind: usize, j: usize| -> (f64, f64) {
        record.column(kind, j).iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    };
    let mut draw = |kind: usize, j: usize| {
        let (lo, hi) = range(kind, j);
        rng.random_range(lo..=hi)
    };
    let kappa0 = [Vector2::new(draw(0, 0), draw(0, 1))];
    let dkappa0 = [Vector2::new(draw(1, 0), draw(1, 1))];
    let run = Simulation::new(arm, &NoH, &mut law)
        .integrator(ExplicitRk::dopri5(1e-10, 1e-12).unwrap())
        .time_span(0.0, 3.0)
        .output_interval(5e-3)
        .initial_state(ArmState::new(&kappa0, &dkappa0).unwrap())
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let value = |k: usize| -> f64 {
        let y = run.state(k);
        (0..2)
            .map(|c| {
                let p = cell.p[0][c];
                let (z, dz) = (y[c] - cell.center[0][c], y[2 + c]);
                p[0][0] * z * z + 2.0 * p[0][1] * z * dz + p[1][1] * dz * dz
            })
            .sum()
    };
    let v0 = value(0);
    let worst = (0..run.len())
        .map(|k| {
            let bound = cell.gain * (-cell.rate * run.times()[k]).exp() * v0 + cell.v_inf;
            // The integrator's error, relative to the scale of V along the run.
            value(k) / (bound + 1e-8 * (v0 + cell.v_inf))
        })
        .fold(0.0, f64::max);
    if worst > 1.0 { EndToEnd::Violated(worst, inside) } else { EndToEnd::Held(inside) }
}

fn end_to_end_experiments() -> usize {
    std::env::var("FLEXARM_IDENTIFY_EXPERIMENTS").ok().and_then(|v| v.parse().ok()).unwrap_or(4)
}

#[test]
fn designed_from_the_identified_box_the_true_loop_obeys_its_certificate_in_95_percent() {
    let n = end_to_end_experiments();
    let runs = seeded_experiments(n, 10.0, 2026);
    // The designs dominate the cost: two threads, experiments interleaved.
    let outcomes: Vec<(usize, EndToEnd)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..2)
            .map(|worker| {
                let runs = &runs;
                scope.spawn(move || {
                    (worker..runs.len())
                        .step_by(2)
                        .map(|e| (e, end_to_end(&runs[e].0, &runs[e].1, e)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let (mut violated, mut refused, mut outside) = (Vec::new(), Vec::new(), 0);
    for (e, outcome) in &outcomes {
        match outcome {
            EndToEnd::Held(inside) => outside += !inside as usize,
            EndToEnd::Violated(ratio, inside) => {
                outside += !inside as usize;
                violated.push((*e, *ratio, *inside));
            }
            EndToEnd::Refused(best) => refused.push((*e, *best)),
        }
    }
    eprintln!(
        "end to end over {n} experiments at rate {DESIGN_RATE}: {} bound violations {violated:?}, {} design refusals \
         {refused:?}, true plant outside the identified box in {outside}",
        violated.len(),
        refused.len()
    );
    assert!((violated.len() + refused.len()) as f64 <= 0.05 * n as f64, "{violated:?} {refused:?}");
}

/// The bound `η0 + η1|e| + η2|ė|` of `fit` at component `j` of a state.
fn eta_at(fit: &identify::Identification, j: usize, kappa: f64, dkappa: f64) -> f64 {
    let eta = &fit.eta;
    eta.eta0 + eta.eta1 * (kappa - eta.centre[j]).abs() + eta.eta2 * dkappa.abs()
}

/// At sample `k` of the true run, the largest `|Δh|` over the vertices of the identified
/// box, per component: `Δh = (l I_p/2)(p_true − p)·(τ, −κ̇, −κ) + h(κ, κ̇)` is what the true
/// plant's `κ̈` (eq. 2, exact) leaves beyond the model with coefficients `p`.
fn true_residual(arm: &Arm, h: &dyn HModel, run: &Trajectory, fit: &identify::Identification, k: usize) -> Vec<f64> {
    let n2 = 2 * arm.n_segments();
    let y = run.state(k);
    let h_true = h.eval(arm, &y[..n2], &y[n2..]);
    (0..n2)
        .map(|j| {
            let s = arm.segments()[j / 2];
            let (want, b) = (truth(&s), fit.bounds[j / 2]);
            let x = [run.torques(k)[j], -y[n2 + j], -y[j]];
            let mut worst = 0.0_f64;
            for vertex in 0..8 {
                let p: [f64; 3] = std::array::from_fn(|c| [b.p1, b.p2, b.p3][c][(vertex >> c) & 1]);
                let linear: f64 = (0..3).map(|c| (want[c] - p[c]) * x[c]).sum();
                worst = worst.max((0.5 * s.length() * s.inertia_density() * linear + h_true[j]).abs());
            }
            worst
        })
        .collect()
}

#[test]
fn eta_covers_the_true_residual_of_a_known_h_at_every_visited_sample_for_every_plant_in_the_box() {
    let arm = Arm::paper(1).unwrap();
    let h = SineViscous::new(-2.0, -0.05).unwrap();
    // The rig without sensor noise: what is left of the measurement error is quantisation.
    let config = PlatformConfig { sensor_noise: 0.0, seed: 5, ..PlatformConfig::default() };
    // Soft feedback and a large chirp swing the curvature far enough (|l·κ| up to ~1) for
    // the sine's curvature to leave a residual well above the quantisation's.
    let pd = PdFeedforward::linear(&arm, 2.0, 2.0, &[Vector2::new(0.3, -0.2)]).unwrap();
    let chirp = Excitation::Chirp { amplitude: 40.0, band: [0.2, 6.0], sweep: 10.0, seed: 3 };
    let experiment = Excited::new(pd, chirp).unwrap();
    let mut rig = Rig::new(&arm, &experiment, config).unwrap();
    let run = Simulation::new(&arm, &h, &mut rig)
        .time_span(0.0, 10.0)
        .output_interval(config.sample_period)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let record = Record::from_rig(&run, rig.samples()).unwrap();
    let fit = identify::identify(&record, &Options { known: measured(&arm), ..Options::default() }).unwrap();
    let eta = &fit.eta;
    let edge = 0.5 * eta.residual_window;
    let (mut worst_ratio, mut true_max, mut at_worst) = (0.0_f64, 0.0_f64, (0.0, 0));
    for k in 0..run.len() {
        let t = run.times()[k];
        let y = run.state(k);
        for (j, r) in true_residual(&arm, &h, &run, &fit, k).into_iter().enumerate() {
            let inside = t >= edge && t <= 10.0 - edge;
            if inside {
                true_max = true_max.max(r);
                let ratio = r / eta_at(&fit, j, y[j], y[2 + j]);
                if ratio > worst_ratio {
                    (worst_ratio, at_worst) = (ratio, (t, j));
                }
            }
        }
    }
    let at_edge = eta.eta0 + eta.eta1 * eta.e_max + eta.eta2 * eta.de_max;
    eprintln!(
        "eta0 {:.4e} (noise floor {:.4e}), eta1 {:.4e}, eta2 {:.4e}, e_max {:.3}, de_max {:.3}; \
         largest true |dh| / bound {worst_ratio:.3} at {at_worst:?}; bound at the edge {at_edge:.4e} = {:.2} x the true max {true_max:.4e}",
        eta.eta0,
        eta.noise_floor,
        eta.eta1,
        eta.eta2,
        eta.e_max,
        eta.de_max,
        at_edge / true_max
    );
    assert!(worst_ratio <= 1.0, "{worst_ratio}");
    // Not wildly loose: measured 2.98x, most of it the quantisation's noise floor.
    assert!(at_edge <= 5.0 * true_max, "{at_edge} vs {true_max}");
}

#[test]
fn eta_on_noise_free_exact_model_data_is_at_the_differentiators_rounding_level() {
    let (arm, record, fit) = exact_identification();
    let eta = &fit.eta;
    let at_edge = eta.eta0 + eta.eta1 * eta.e_max + eta.eta2 * eta.de_max;
    // The scale of the terms of eq. (2) in h units, (l I_p/2)·EI*/I_p·|κ|.
    let scale = arm
        .segments()
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let kappa = (0..2).flat_map(|c| record.column(0, 2 * i + c).iter()).fold(0.0_f64, |m, v| m.max(v.abs()));
            0.5 * s.length() * s.effective_stiffness() * kappa
        })
        .fold(0.0, f64::max);
    eprintln!(
        "noise-free exact model: eta0 {:.3e} (noise floor {:.3e}), eta1 {:.3e}, eta2 {:.3e}; at the edge {at_edge:.3e}, {:.2e} of the terms' scale {scale:.3e}",
        eta.eta0,
        eta.noise_floor,
        eta.eta1,
        eta.eta2,
        at_edge / scale
    );
    assert!(at_edge <= 1e-6 * scale, "{at_edge} vs {scale}");
}
