//! Figures of a run (feature `plots`): curvatures and torques against time, the 3D
//! backbone at several instants and the tip path, each saved as SVG and PNG. The
//! `flexarm simulate --plots DIR` command and the examples draw through this module.
//!
//! Every figure is drawn once through a backend-generic function. Only pure-Rust plotters
//! backends are used; PNG text goes through `ab_glyph` with the DejaVu Sans font embedded
//! from the `dejavu` crate, so no system font library is needed.

use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};
use plotters::coord::Shift;
use plotters::coord::cartesian::Cartesian3d;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::kinematics::Backbone;
use crate::model::Arm;
use crate::trajectory::Trajectory;

/// Any error of drawing or saving a figure (plotters' backends have their own types).
pub type PlotError = Box<dyn std::error::Error>;

/// One labelled run to plot.
pub struct Run<'a> {
    /// Legend label.
    pub label: String,
    /// The trajectory.
    pub trajectory: &'a Trajectory,
    /// Line colour.
    pub color: RGBColor,
    /// Line width in pixels. Use 1 for noisy signals: plotters joins thick polylines with
    /// unlimited miters, which turn every sharp zig-zag into a long spike in the PNG.
    pub width: u32,
}

/// Colours of the runs, in order.
pub const PALETTE: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

/// Registers the embedded DejaVu Sans font for plotters' `sans-serif` family (all styles).
/// Idempotent.
pub fn register_fonts() -> Result<(), PlotError> {
    let faces: [(FontStyle, &'static [u8]); 4] = [
        (FontStyle::Normal, dejavu::sans::regular()),
        (FontStyle::Bold, dejavu::sans::bold()),
        (FontStyle::Italic, dejavu::sans::oblique()),
        (FontStyle::Oblique, dejavu::sans::oblique()),
    ];
    for (style, bytes) in faces {
        register_font("sans-serif", style, bytes).map_err(|_| "the embedded DejaVu Sans font is invalid")?;
    }
    Ok(())
}

/// Something drawn on one drawing area, saved as SVG and PNG.
pub trait Figure {
    /// Size in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws onto `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static;
}

/// Saves `figure` as `dir/stem.svg` and `dir/stem.png`; returns both paths.
pub fn save(figure: &impl Figure, dir: &Path, stem: &str) -> Result<Vec<PathBuf>, PlotError> {
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    {
        let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
        figure.draw(&root)?;
        root.present()?;
    }
    {
        let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
        figure.draw(&root)?;
        root.present()?;
    }
    Ok(vec![svg, png])
}

fn padded_range(lo: f64, hi: f64, min_span: f64) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (lo.min(hi), lo.max(hi));
    if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        lo = mid - 0.5 * min_span;
        hi = mid + 0.5 * min_span;
    }
    let pad = 0.08 * (hi - lo);
    (lo - pad)..(hi + pad)
}

/// The runs, widest line first, so thin (noisy) lines are drawn on top and stay visible.
fn by_width<'r, 'a>(runs: &'r [Run<'a>]) -> Vec<&'r Run<'a>> {
    let mut sorted: Vec<&Run<'a>> = runs.iter().collect();
    sorted.sort_by_key(|r| std::cmp::Reverse(r.width));
    sorted
}

/// What a time-series panel shows.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// `κ_θ`, `κ_q` (1/m), with the targets.
    Curvature,
    /// `τ_θ`, `τ_q` (N·m).
    Torque,
}

/// Curvatures or torques against time: one row per segment, one column per component.
pub struct TimeSeries<'a> {
    /// Figure title.
    pub title: String,
    /// The runs.
    pub runs: &'a [Run<'a>],
    /// Targets `κ_d` per segment (drawn dashed on curvature panels).
    pub target: &'a [Vector2<f64>],
    /// Which quantity.
    pub quantity: Quantity,
}

impl Figure for TimeSeries<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 60 + 300 * self.target.len() as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let root = root.titled(&self.title, ("sans-serif", 26))?;
        let n = self.target.len();
        let panels = root.split_evenly((n, 2));
        for (p, area) in panels.iter().enumerate() {
            let (i, c) = (p / 2, p % 2);
            let value = |traj: &Trajectory, k: usize| match self.quantity {
                Quantity::Curvature => traj.kappa(k, i)[c],
                Quantity::Torque => traj.torque(k, i)[c],
            };
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            let mut t_end: f64 = 0.0;
            for run in self.runs {
                let tr = run.trajectory;
                for k in 0..tr.len() {
                    lo = lo.min(value(tr, k));
                    hi = hi.max(value(tr, k));
                }
                t_end = t_end.max(*tr.times().last().unwrap_or(&1.0));
            }
            if self.quantity == Quantity::Curvature {
                lo = lo.min(self.target[i][c]);
                hi = hi.max(self.target[i][c]);
            }
            let min_span = if self.quantity == Quantity::Curvature { 0.02 } else { 0.2 };
            let (symbol, unit) = match (self.quantity, c) {
                (Quantity::Curvature, 0) => ("κ_θ", "1/m"),
                (Quantity::Curvature, _) => ("κ_q", "1/m"),
                (Quantity::Torque, 0) => ("τ_θ", "N·m"),
                (Quantity::Torque, _) => ("τ_q", "N·m"),
            };
            let mut chart = ChartBuilder::on(area)
                .caption(format!("segment {}: {symbol}", i + 1), ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_end, padded_range(lo, hi, min_span))?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(format!("{symbol} ({unit})"))
                .label_style(("sans-serif", 14))
                .light_line_style(BLACK.mix(0.06))
                .draw()?;
            for run in by_width(self.runs) {
                let tr = run.trajectory;
                let style = run.color.stroke_width(run.width);
                chart
                    .draw_series(LineSeries::new((0..tr.len()).map(|k| (tr.times()[k], value(tr, k))), style))?
                    .label(run.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            if self.quantity == Quantity::Curvature {
                let goal = self.target[i][c];
                chart
                    .draw_series(DashedLineSeries::new(vec![(0.0, goal), (t_end, goal)], 8, 5, BLACK.stroke_width(1)))?
                    .label(format!("target {goal:+.4} 1/m"))
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            }
            // The curves leave their start for the target: put the legend on the far side.
            let rising = self.runs.first().is_some_and(|r| {
                let tr = r.trajectory;
                !tr.is_empty() && value(tr, tr.len() - 1) >= value(tr, 0)
            });
            let corner = if rising { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight };
            chart
                .configure_series_labels()
                .position(corner)
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .draw()?;
        }
        Ok(())
    }
}

/// Index of the sample closest to time `t`.
pub fn sample_at(trajectory: &Trajectory, t: f64) -> usize {
    let times = trajectory.times();
    let k = times.partition_point(|&s| s < t).min(times.len() - 1);
    if k > 0 && (times[k - 1] - t).abs() <= (times[k] - t).abs() { k - 1 } else { k }
}

/// The backbone at sample `k`.
pub fn backbone(arm: &Arm, trajectory: &Trajectory, k: usize) -> Result<Backbone, PlotError> {
    Ok(Backbone::from_flat(arm, &trajectory.state(k)[..2 * arm.n_segments()])?)
}

/// Plotters' 3D charts have `y` up: map the arm's `(x, y, z)` (z up) to `(x, z, y)`.
fn up(p: &Vector3<f64>) -> (f64, f64, f64) {
    (p.x, p.z, p.y)
}

/// A 3D box around `points` (plotters order: x, vertical z, y). The two horizontal axes
/// share one span, so the horizontal plane is not distorted; the vertical axis is fitted on
/// its own. Returns the ranges and the horizontal magnification relative to the vertical.
fn box_3d(points: &[Vector3<f64>], min_span: f64) -> ([std::ops::Range<f64>; 3], f64) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let horizontal = (hi.x - lo.x).max(hi.y - lo.y).max(min_span);
    let vertical = (hi.z - lo.z).max(min_span);
    let ranges = [
        padded_range(lo.x, hi.x, horizontal),
        padded_range(lo.z, hi.z, vertical),
        padded_range(lo.y, hi.y, horizontal),
    ];
    (ranges, vertical / horizontal)
}

/// The chart type of the 3D figures.
type Chart3d<'a, DB> = ChartContext<'a, DB, Cartesian3d<RangedCoordf64, RangedCoordf64, RangedCoordf64>>;

fn draw_3d_axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    ranges: [std::ops::Range<f64>; 3],
    magnification: f64,
) -> Result<Chart3d<'a, DB>, PlotError>
where
    DB::ErrorType: 'static,
{
    let [x, y, z] = ranges;
    let (x_span, y_span, z_span) = (x.clone(), y.clone(), z.clone());
    let mut chart = ChartBuilder::on(area).caption(title, ("sans-serif", 24)).margin(20).build_cartesian_3d(x, y, z)?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.25;
        pb.scale = 0.72;
        pb.into_matrix()
    });
    // Enough decimals to tell neighbouring ticks (about 5 per axis) apart.
    let decimals = |r: &std::ops::Range<f64>| (-((r.end - r.start) / 5.0).log10()).ceil().clamp(0.0, 5.0) as usize + 1;
    let (dx, dy, dz) = (decimals(&x_span), decimals(&y_span), decimals(&z_span));
    let fx = move |v: &f64| format!("{v:.dx$}");
    let fy = move |v: &f64| format!("{v:.dy$}");
    let fz = move |v: &f64| format!("{v:.dz$}");
    chart
        .configure_axes()
        .light_grid_style(BLACK.mix(0.1))
        .max_light_lines(3)
        .label_style(("sans-serif", 13))
        .x_formatter(&fx)
        .y_formatter(&fy)
        .z_formatter(&fz)
        .draw()?;
    let note = if (magnification - 1.0).abs() > 0.05 {
        format!("axes in m: x (left), y (right), z vertical; base at the origin; horizontal scale ×{magnification:.1}")
    } else {
        "axes in m: x (left), y (right), z vertical; base at the origin".to_string()
    };
    area.draw(&Text::new(
        note,
        (20, area.dim_in_pixel().1 as i32 - 24),
        ("sans-serif", 14).into_font().color(&BLACK.mix(0.7)),
    ))?;
    Ok(chart)
}

/// Colour of the `j`-th of `n` instants: light to dark along a blue–purple ramp.
fn instant_color(j: usize, n: usize) -> RGBColor {
    let f = if n > 1 { j as f64 / (n - 1) as f64 } else { 1.0 };
    let lerp = |a: f64, b: f64| (a + (b - a) * f) as u8;
    RGBColor(lerp(150.0, 60.0), lerp(200.0, 20.0), lerp(240.0, 120.0))
}

/// The 3D backbone of one run at several instants (the paper's "3D motion"), with the
/// target shape dashed-grey and joints marked; axes in metres, equal scale.
pub struct Backbone3d<'a> {
    /// Figure title.
    pub title: String,
    /// The arm (segment lengths).
    pub arm: &'a Arm,
    /// The run.
    pub trajectory: &'a Trajectory,
    /// Target curvatures (target shape drawn in grey).
    pub target: &'a [Vector2<f64>],
    /// Instants to draw (s).
    pub instants: &'a [f64],
}

impl Figure for Backbone3d<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 800)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let mut shapes = Vec::new();
        for &t in self.instants {
            let k = sample_at(self.trajectory, t);
            shapes.push((self.trajectory.times()[k], backbone(self.arm, self.trajectory, k)?));
        }
        let goal = Backbone::from_arm(self.arm, self.target)?;
        let mut all: Vec<Vector3<f64>> = Vec::new();
        for (_, b) in &shapes {
            all.extend(b.points(16)?);
        }
        all.extend(goal.points(16)?);
        let (ranges, magnification) = box_3d(&all, 0.05);
        let mut chart = draw_3d_axes(root, &self.title, ranges, magnification)?;
        let n = shapes.len();
        for (j, (t, b)) in shapes.iter().enumerate() {
            let color = instant_color(j, n);
            chart
                .draw_series(LineSeries::new(b.points(24)?.iter().map(up), color.stroke_width(3)))?
                .label(format!("t = {t:.2} s"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
            chart.draw_series(b.joints().iter().map(|p| Circle::new(up(&p.position), 3, color.filled())))?;
        }
        let grey = RGBColor(120, 120, 120);
        chart
            .draw_series(goal.points(24)?.iter().step_by(2).map(|p| Circle::new(up(p), 2, grey.filled())))?
            .label("target shape")
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, grey.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()?;
        Ok(())
    }
}

/// The tip path of each run in 3D, start and end marked, target tip as a cross.
pub struct TipPath<'a> {
    /// Figure title.
    pub title: String,
    /// The arm.
    pub arm: &'a Arm,
    /// The runs.
    pub runs: &'a [Run<'a>],
    /// Target curvatures.
    pub target: &'a [Vector2<f64>],
}

impl Figure for TipPath<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 800)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let mut paths = Vec::new();
        for run in self.runs {
            let tr = run.trajectory;
            let mut path = Vec::with_capacity(tr.len());
            for k in 0..tr.len() {
                path.push(backbone(self.arm, tr, k)?.tip().position);
            }
            paths.push(path);
        }
        let goal = Backbone::from_arm(self.arm, self.target)?.tip().position;
        let mut all: Vec<Vector3<f64>> = paths.iter().flatten().copied().collect();
        all.push(goal);
        let (ranges, magnification) = box_3d(&all, 0.002);
        let mut chart = draw_3d_axes(root, &self.title, ranges, magnification)?;
        let mut order: Vec<usize> = (0..self.runs.len()).collect();
        order.sort_by_key(|&r| std::cmp::Reverse(self.runs[r].width));
        for (run, path) in order.iter().map(|&r| (&self.runs[r], &paths[r])) {
            let color = run.color;
            let style = color.stroke_width(run.width);
            chart
                .draw_series(LineSeries::new(path.iter().map(up), style))?
                .label(run.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            if let (Some(first), Some(last)) = (path.first(), path.last()) {
                chart.draw_series([Circle::new(up(first), 4, color.filled()), Circle::new(up(last), 5, color)])?;
            }
        }
        chart
            .draw_series([Cross::new(up(&goal), 7, BLACK.stroke_width(2))])?
            .label("target tip")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()?;
        Ok(())
    }
}

/// Writes the four figures (curvature, torque, backbone, tip path) of `runs` into `dir`
/// as SVG and PNG; the backbone figure shows the first run at `instants` (s). Returns
/// every file written.
///
/// # Errors
/// Any error of the plotting backends or the file system.
pub fn write_figures(
    dir: &Path,
    title: &str,
    arm: &Arm,
    runs: &[Run<'_>],
    target: &[Vector2<f64>],
    instants: &[f64],
) -> Result<Vec<PathBuf>, PlotError> {
    let first = runs.first().ok_or("write_figures needs at least one run")?;
    register_fonts()?;
    let mut files = Vec::new();
    let curvature = TimeSeries { title: format!("{title}: curvatures"), runs, target, quantity: Quantity::Curvature };
    files.extend(save(&curvature, dir, "curvature")?);
    let torque = TimeSeries { title: format!("{title}: torques"), runs, target, quantity: Quantity::Torque };
    files.extend(save(&torque, dir, "torque")?);
    let shape = Backbone3d {
        title: format!("{title}: 3D motion ({})", first.label),
        arm,
        trajectory: first.trajectory,
        target,
        instants,
    };
    files.extend(save(&shape, dir, "backbone")?);
    let tip = TipPath { title: format!("{title}: tip path"), arm, runs, target };
    files.extend(save(&tip, dir, "tip_path")?);
    Ok(files)
}

/// Instants for the backbone figure of a run that ends at `t_end`: the start, five points
/// crowded towards it (where the arm moves most) and the end.
pub fn default_instants(t_end: f64) -> Vec<f64> {
    [0.0, 0.01, 0.02, 0.04, 0.07, 0.12, 1.0].iter().map(|f| f * t_end).collect()
}
