//! Work-precision diagram for fig5-bench, the way SciMLBenchmarks draws them:
//! for every integrator (dopri5, dop853, the exponential method, the `ode_solvers` adapter,
//! SDIRK4, RK4, fixed-step Dopri5, semi-implicit Euler) and a sweep of tolerances (or fixed
//! steps), the error of the state at `t = 10` against a high-accuracy reference, against the
//! wall-clock time of one run. scipy's RK45, DOP853, LSODA and Radau join the plot (dashed)
//! when `benches/compare_scipy.py` has written `benches/out/scipy_work_precision.csv`
//! (its errors are against its own DOP853 reference at rtol 1e-13).
//!
//! The closed loop settles exponentially (slowest pole ≈ 3.6 /s), so by `t = 10` most of a
//! method's transient error has decayed by `e^{-36}` and fixed-step methods all look exact.
//! The example therefore also records the error at `t = 1`, mid-transient (every run is
//! stopped exactly at `t = 1` on its way to `t = 10`), and plots both.
//!
//! fig5-bench: default plant, 2 segments, `κ_d = (−π/14, −π/24)` for both, `k1 = 20`,
//! `k2 = 8`, PD with linear feedforward, `h = SineViscous(−0.3, −0.1)`, from rest,
//! `t ∈ [0, 10]`.
//!
//! The reference is adaptive Dormand–Prince at `rtol = 1e-13`, cross-checked against SDIRK4
//! at `rtol = 1e-11` and fixed-step RK4 at `dt = 1e-4` (their distances are printed) and
//! against the loop's rest point `κ_1 = (−0.208397863149, −0.121555060172)`.
//!
//! Writes `out/work_precision/work_precision.csv` and the plot as `work_precision.svg` and
//! `work_precision.png` in the same folder.
//! Run with `cargo run --release --example work_precision` (times depend on machine load).

use std::error::Error;
use std::fs;
use std::io::Write;
use std::time::Instant;

use flexarm::ClosedLoop;
use flexarm::control::PdFeedforward;
use flexarm::integrate::{ExplicitRk, Exponential, Integrator, OdeSolversDopri5, Sdirk4, SemiImplicitEuler, Stats};
use flexarm::model::{Arm, SineViscous};
use flexarm::paper::Fig5Bench;
use plotters::prelude::*;

mod common;

const T_END: f64 = 10.0;
/// Mid-transient checkpoint.
const T_MID: f64 = 1.0;
const OUT_DIR: &str = "out/work_precision";
/// scipy's points, written by `benches/compare_scipy.py`.
const SCIPY_CSV: &str = "benches/out/scipy_work_precision.csv";
/// scipy's methods as `compare_scipy.py` names them, and their labels here.
const SCIPY: [(&str, &str); 4] =
    [("RK45", "scipy RK45"), ("DOP853", "scipy DOP853"), ("LSODA", "scipy LSODA"), ("Radau", "scipy Radau")];
/// Final `κ` of segment 1: the loop's rest point (docs/theory.md §7.4).
const PUBLISHED: [f64; 2] = Fig5Bench::REFERENCE_FINAL_KAPPA;

struct Problem {
    arm: Arm,
    ctrl: PdFeedforward,
    h: SineViscous,
}

impl Problem {
    fn fig5_bench() -> Result<Self, flexarm::Error> {
        let p = Fig5Bench::new(2)?;
        Ok(Problem { arm: p.arm().clone(), ctrl: p.controller().clone(), h: *p.h_model() })
    }

    /// One run with a fresh copy of `proto`: states at `T_MID` and `T_END`, work counters.
    fn solve(&self, proto: &dyn Fn() -> Box<dyn Integrator>) -> Result<Solution, Box<dyn Error>> {
        let mut integ = proto();
        let mut sys = ClosedLoop::new(&self.arm, &self.h, &self.ctrl)?;
        integ.init(&mut sys, 0.0, &vec![0.0; self.arm.state_dim()])?;
        while integ.t() < T_MID {
            integ.step(&mut sys, T_MID)?;
        }
        let mid = integ.y().to_vec();
        while integ.t() < T_END {
            integ.step(&mut sys, T_END)?;
        }
        Ok(Solution { mid, end: integ.y().to_vec(), stats: integ.stats() })
    }

    /// Median wall time of one run over enough repeats to fill ~0.1 s (at least 3).
    fn time(&self, proto: &dyn Fn() -> Box<dyn Integrator>) -> Result<f64, Box<dyn Error>> {
        let start = Instant::now();
        self.solve(proto)?;
        let once = start.elapsed().as_secs_f64();
        let repeats = ((0.1 / once.max(1e-9)) as usize).clamp(3, 2000);
        let mut times = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            let start = Instant::now();
            std::hint::black_box(self.solve(proto)?);
            times.push(start.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    }
}

struct Solution {
    mid: Vec<f64>,
    end: Vec<f64>,
    stats: Stats,
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

type Maker = Box<dyn Fn() -> Box<dyn Integrator>>;

/// `(integrator, setting label, maker)` for every point of the sweep.
fn sweep() -> Vec<(&'static str, String, Maker)> {
    let mut v: Vec<(&'static str, String, Maker)> = Vec::new();
    let tols = |lo: i32, hi: i32| (lo..=hi).map(|k| 10f64.powi(-k));
    for rtol in tols(3, 12) {
        v.push((
            "dopri5",
            format!("rtol{rtol:e}"),
            Box::new(move || Box::new(ExplicitRk::dopri5(rtol, rtol * 1e-3).unwrap())),
        ));
    }
    for rtol in tols(3, 12) {
        v.push((
            "dop853",
            format!("rtol{rtol:e}"),
            Box::new(move || Box::new(ExplicitRk::dop853(rtol, rtol * 1e-3).unwrap())),
        ));
    }
    for rtol in tols(3, 12) {
        v.push((
            "exponential",
            format!("rtol{rtol:e}"),
            Box::new(move || Box::new(Exponential::new(rtol, rtol * 1e-3).unwrap())),
        ));
    }
    for rtol in tols(3, 12) {
        v.push((
            "adapter-dopri5",
            format!("rtol{rtol:e}"),
            Box::new(move || Box::new(OdeSolversDopri5::new(rtol, rtol * 1e-3).unwrap())),
        ));
    }
    for rtol in tols(3, 10) {
        v.push((
            "implicit",
            format!("rtol{rtol:e}"),
            Box::new(move || Box::new(Sdirk4::new(rtol, rtol * 1e-3).unwrap())),
        ));
    }
    for dt in [4e-2, 2e-2, 1e-2, 5e-3, 2e-3, 1e-3, 5e-4] {
        v.push(("rk4", format!("dt{dt:e}"), Box::new(move || Box::new(ExplicitRk::rk4(dt).unwrap()))));
    }
    for dt in [4e-2, 2e-2, 1e-2, 5e-3, 2e-3, 1e-3] {
        v.push((
            "dopri5-fixed",
            format!("dt{dt:e}"),
            Box::new(move || Box::new(ExplicitRk::dopri5_fixed(dt).unwrap())),
        ));
    }
    for dt in [1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5] {
        v.push((
            "semi-implicit-euler",
            format!("dt{dt:e}"),
            Box::new(move || Box::new(SemiImplicitEuler::new(dt).unwrap())),
        ));
    }
    v
}

struct Point {
    integrator: &'static str,
    setting: String,
    error: f64,
    error_mid: f64,
    time: f64,
    stats: Stats,
}

fn main() -> Result<(), Box<dyn Error>> {
    // plotters measures text with ab_glyph: the embedded DejaVu Sans must be registered.
    common::register_fonts()?;
    let problem = Problem::fig5_bench()?;
    let reference = problem.solve(&|| Box::new(ExplicitRk::dopri5(1e-13, 1e-15).unwrap()))?;
    let sdirk = problem.solve(&|| Box::new(Sdirk4::new(1e-11, 1e-13).unwrap()))?;
    let rk4 = problem.solve(&|| Box::new(ExplicitRk::rk4(1e-4).unwrap()))?;
    println!("reference: dopri5 rtol 1e-13 ({} steps)", reference.stats.accepted_steps);
    println!("  final kappa_1 = ({:.12}, {:.12})", reference.end[0], reference.end[1]);
    println!("  vs published:      {:.2e}", max_abs_diff(&reference.end[..2], &PUBLISHED));
    for (name, other) in [("sdirk4 rtol 1e-11", &sdirk), ("rk4 dt 1e-4", &rk4)] {
        let (mid, end) = (max_abs_diff(&reference.mid, &other.mid), max_abs_diff(&reference.end, &other.end));
        println!("  vs {name}: {mid:.2e} at t = {T_MID}, {end:.2e} at t = {T_END}");
    }

    let mut points = Vec::new();
    for (integrator, setting, make) in sweep() {
        let sol = problem.solve(&make)?;
        // Floor at 1e-16: below it the reference itself is the error.
        let error = max_abs_diff(&sol.end, &reference.end).max(1e-16);
        let error_mid = max_abs_diff(&sol.mid, &reference.mid).max(1e-16);
        let time = problem.time(&make)?;
        println!(
            "{integrator:>20} {setting:>10}: error(t=10) {error:9.2e}  error(t=1) {error_mid:9.2e}  time {:10.1} us  rhs {:>8}",
            time * 1e6,
            sol.stats.rhs_evals
        );
        points.push(Point { integrator, setting, error, error_mid, time, stats: sol.stats });
    }

    fs::create_dir_all(OUT_DIR)?;
    let mut csv = fs::File::create(format!("{OUT_DIR}/work_precision.csv"))?;
    writeln!(csv, "integrator,setting,error_t10,error_t1,time_s,rhs_evals,accepted_steps,rejected_steps")?;
    for p in &points {
        let s = p.stats;
        writeln!(
            csv,
            "{},{},{:e},{:e},{:e},{},{},{}",
            p.integrator, p.setting, p.error, p.error_mid, p.time, s.rhs_evals, s.accepted_steps, s.rejected_steps
        )?;
    }
    let scipy = read_scipy()?;
    if scipy.is_empty() {
        println!("no {SCIPY_CSV}: run benches/compare_scipy.py to add scipy's methods");
    }
    points.extend(scipy);
    plot(&points, &format!("{OUT_DIR}/work_precision"))?;
    println!("wrote {OUT_DIR}/work_precision.csv, .svg and .png");
    Ok(())
}

/// scipy's points from [`SCIPY_CSV`] (columns `method,rtol,error_t10,error_t1,time_s,nfev`);
/// none if the file is absent.
fn read_scipy() -> Result<Vec<Point>, Box<dyn Error>> {
    let Ok(text) = fs::read_to_string(SCIPY_CSV) else { return Ok(Vec::new()) };
    let mut points = Vec::new();
    for line in text.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let [method, rtol, error, error_mid, time, nfev] = f[..] else {
            return Err(format!("{SCIPY_CSV}: expected 6 columns in {line:?}").into());
        };
        let Some(&(_, integrator)) = SCIPY.iter().find(|(m, _)| *m == method) else {
            return Err(format!("{SCIPY_CSV}: unknown method {method:?}").into());
        };
        let stats = Stats { rhs_evals: nfev.parse()?, ..Stats::default() };
        let (error, error_mid, time) = (error.parse()?, error_mid.parse()?, time.parse()?);
        points.push(Point { integrator, setting: format!("rtol{rtol}"), error, error_mid, time, stats });
    }
    Ok(points)
}

fn plot(points: &[Point], stem: &str) -> Result<(), Box<dyn Error>> {
    let size = (1400, 650);
    draw(SVGBackend::new(&format!("{stem}.svg"), size).into_drawing_area(), points)?;
    draw(BitMapBackend::new(&format!("{stem}.png"), size).into_drawing_area(), points)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    points: &[Point],
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(700);
    panel(&left, points, "error at t = 10 (settled)", |p| p.error)?;
    panel(&right, points, "error at t = 1 (mid-transient)", |p| p.error_mid)?;
    root.present()?;
    Ok(())
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    points: &[Point],
    title: &str,
    error: impl Fn(&Point) -> f64,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let (emin, emax) = points.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| (a.min(error(p)), b.max(error(p))));
    let (tmin, tmax) = points.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| (a.min(p.time), b.max(p.time)));
    let mut chart = ChartBuilder::on(area)
        .caption(format!("fig5-bench work-precision: {title}"), ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((emin / 3.0..emax * 3.0).log_scale(), (tmin / 2.0..tmax * 2.0).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("max |y - y_ref| over the state")
        .y_desc("time per run [s]")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    let names =
        ["dopri5", "dop853", "exponential", "adapter-dopri5", "implicit", "rk4", "dopri5-fixed", "semi-implicit-euler"];
    let colours = [RED, RGBColor(255, 140, 0), RGBColor(128, 0, 128), BLUE, GREEN, MAGENTA, CYAN, BLACK];
    for (name, colour) in names.iter().zip(colours) {
        // In sweep order (loose to tight), so each line reads as one tolerance sweep.
        let series: Vec<(f64, f64)> =
            points.iter().filter(|p| p.integrator == *name).map(|p| (error(p), p.time)).collect();
        chart
            .draw_series(LineSeries::new(series, colour.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    // scipy: dashed, each method in the colour of its flexarm counterpart (LSODA and Radau
    // in those of the implicit and the exponential method).
    let scipy_colours = [RED, RGBColor(255, 140, 0), GREEN, RGBColor(128, 0, 128)];
    for (&(_, name), colour) in SCIPY.iter().zip(scipy_colours) {
        let series: Vec<(f64, f64)> =
            points.iter().filter(|p| p.integrator == name).map(|p| (error(p), p.time)).collect();
        if series.is_empty() {
            continue;
        }
        chart
            .draw_series(DashedLineSeries::new(series, 6, 4, colour.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(1)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
