//! `simulate`: run a scenario, write its CSV, and say on stderr what happened.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use flexarm::kinematics::Backbone;
use flexarm::model::Arm;
use flexarm::paper::StepMetrics;
use flexarm::plots::{self, PALETTE, Run};
use flexarm::{Outcome, Trajectory};
use nalgebra::Vector2;

use crate::{Failure, bad, create, load, to_stdout};

/// Share of the commanded step beyond which the summary warns that a run ended far from
/// its target.
const FAR_FROM_TARGET: f64 = 0.1;

/// Backbone points per segment in the `--backbone` CSV (joints included).
const BACKBONE_POINTS_PER_SEGMENT: usize = 8;

/// What `simulate` writes besides the run itself.
pub(crate) struct Outputs {
    /// The trajectory CSV's file; standard output when `None`.
    pub(crate) csv: Option<PathBuf>,
    /// The summary paragraph on stderr (off with `--quiet`).
    pub(crate) summary: bool,
    /// The integrator's work on stderr (`--stats`).
    pub(crate) stats: bool,
    /// The figures' folder (`--plots`).
    pub(crate) plots: Option<PathBuf>,
    /// The backbone CSV's file (`--backbone`).
    pub(crate) backbone: Option<PathBuf>,
}

pub(crate) fn simulate(spec: &str, outputs: &Outputs) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let prepared = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let (arm, target, method) = (prepared.arm.clone(), prepared.target.clone(), prepared.integrator.name().to_owned());
    // Opened before the run (after validation, so a bad scenario leaves the files alone):
    // an unwritable path fails now, not after the whole integration.
    let csv = outputs.csv.as_deref().map(create).transpose()?;
    let backbone = outputs.backbone.as_deref().map(create).transpose()?;
    if let Some(dir) = &outputs.plots {
        std::fs::create_dir_all(dir).map_err(|e| bad(format!("{}: cannot create: {e}", dir.display())))?;
    }
    // The loop certificate's check of a fixed step, as a warning: a run whose steps grow
    // the error on the loop's own decaying linear part follows the method, not the flow.
    let unstable_step = prepared.loop_certifier().ok().and_then(|c| c.fixed_step_leaves_the_flow());
    let start = Instant::now();
    let run = prepared.run();
    let wall = start.elapsed();
    let run = run.map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let trajectory = run.trajectory;
    let failure = match run.outcome {
        Outcome::Completed => None,
        Outcome::Diverged(source) => {
            let reached = trajectory.times().last().copied().unwrap_or(0.0);
            let mut message = format!(
                "{}: the run diverged at t = {}: {}; the CSV holds the {} samples up to t = {reached}",
                loaded.origin,
                source.t,
                source.kind,
                trajectory.len()
            );
            if let Some(reason) = &unstable_step {
                let _ = write!(message, " ({reason})");
            }
            Some(Failure { status: 3, message })
        }
        // No observer of this run stops it.
        Outcome::Interrupted { t } => {
            Some(Failure { status: 3, message: format!("{}: the run was interrupted at t = {t}", loaded.origin) })
        }
    };
    match (&outputs.csv, csv) {
        (Some(path), Some(file)) => flexarm::csv::write(&arm, &trajectory, std::io::BufWriter::new(file))
            .map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))?,
        _ => to_stdout(|out| flexarm::csv::write(&arm, &trajectory, out))?,
    }
    if let (Some(path), Some(file)) = (&outputs.backbone, backbone) {
        flexarm::csv::write_backbone(&arm, &trajectory, BACKBONE_POINTS_PER_SEGMENT, std::io::BufWriter::new(file))
            .map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))?;
    }
    if let Some(dir) = &outputs.plots {
        let title = loaded.origin.trim_start_matches("built-in ").trim_matches('`');
        let runs = [Run { label: method.clone(), trajectory: &trajectory, color: PALETTE[0], width: 2 }];
        let t_end = trajectory.times().last().copied().unwrap_or(0.0);
        plots::write_figures(dir, title, &arm, &runs, &target, &plots::default_instants(t_end))
            .map_err(|e| bad(format!("{}: cannot plot: {e}", dir.display())))?;
    }
    if outputs.stats {
        eprintln!("flexarm: {}", stats(&method, &trajectory, wall));
    }
    if outputs.summary && failure.is_none() {
        eprintln!("flexarm: {}: {}", loaded.origin, summary(&arm, &trajectory, &target, unstable_step.as_deref()));
    }
    failure.map_or(Ok(()), Err)
}

/// `--stats`: the integrator's work and the wall time of the run.
fn stats(method: &str, trajectory: &Trajectory, wall: Duration) -> String {
    let s = trajectory.stats();
    format!(
        "{method}: {} steps ({} accepted, {} rejected), {} right-hand-side evaluations, wall time {:.3} ms",
        s.accepted_steps + s.rejected_steps,
        s.accepted_steps,
        s.rejected_steps,
        s.rhs_evals,
        wall.as_secs_f64() * 1e3
    )
}

/// One paragraph: per segment the 2% settling time, the final curvature error and the
/// final position of the segment's tip (its far end; the arm's tip for the last one), then a warning
/// for every segment that ends farther from its target than [`FAR_FROM_TARGET`] of the
/// commanded step (for a segment held where it started, of the run's largest step), and
/// `unstable_step`, why the configured fixed step does not follow the loop's flow, if it
/// does not.
fn summary(arm: &Arm, trajectory: &Trajectory, target: &[Vector2<f64>], unstable_step: Option<&str>) -> String {
    let (Some(&t_end), Some(last)) = (trajectory.times().last(), trajectory.len().checked_sub(1)) else {
        return "no samples".to_owned();
    };
    let mut s = format!("t = {t_end} s, {} samples", trajectory.len());
    let metrics = StepMetrics::of_trajectory(trajectory, target).unwrap_or_default();
    let ends = Backbone::from_flat(arm, &trajectory.state(last)[..2 * arm.n_segments()]).map(|b| b.joints());
    // The Euclidean distance without overflow: a run that blew up by 10²⁰⁰ still reports
    // its error, not `inf`.
    let distance = |goal: &Vector2<f64>, kappa: Vector2<f64>| (goal.x - kappa.x).hypot(goal.y - kappa.y);
    let steps: Vec<f64> = target.iter().enumerate().map(|(i, goal)| distance(goal, trajectory.kappa(0, i))).collect();
    let largest = steps.iter().copied().fold(0.0, f64::max);
    let mut warnings = String::new();
    for (i, goal) in target.iter().enumerate() {
        let settled = metrics.get(i).and_then(|[a, b]| Some(a.settling_time?.max(b.settling_time?)));
        let settled = settled.map_or_else(|| "not settled (2%)".to_owned(), |t| format!("settled (2%) at {t} s"));
        let error = distance(goal, trajectory.kappa(last, i));
        let _ = write!(s, "; segment[{i}] {settled}, final error {error:.3e} 1/m");
        if let Ok(joints) = &ends {
            let p = joints[i + 1].position;
            let _ = write!(s, ", tip at ({:.4}, {:.4}, {:.4}) m", p.x, p.y, p.z);
        }
        let step = if steps[i] > 0.0 { steps[i] } else { largest };
        if step > 0.0 && error > FAR_FROM_TARGET * step {
            let (error, share) = (fixed_or_exponent(error, 3), fixed_or_exponent(100.0 * error / step, 0));
            let _ = write!(
                warnings,
                " warning: segment[{i}] ends {error} 1/m from its target, {share}% of the commanded step of {step:.3} 1/m."
            );
        }
    }
    s.push('.');
    if let Some(reason) = unstable_step {
        let _ =
            write!(warnings, " warning: {reason}; the samples show the method's instability, not the loop's response.");
    }
    s + &warnings
}

/// `x` with `decimals` decimals, or in exponent form from 10⁶ on (a run that blew up
/// would otherwise print hundreds of digits).
fn fixed_or_exponent(x: f64, decimals: usize) -> String {
    if x.abs() < 1e6 { format!("{x:.decimals$}") } else { format!("{x:.3e}") }
}
