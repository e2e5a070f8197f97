//! Identification end to end: an experiment on the emulated platform (sensor noise,
//! quantisation, 500 Hz zero-order hold, motor lag, saturation) with a chirp torque on a
//! plant whose parameters the example keeps to itself; `identify` with the measured `I_p`
//! and `l`; gains designed for the identified box; their robust certificate; and the TRUE
//! plant's loop with those gains, checked against the bound of the certificate's cell that
//! holds it.
//!
//! Writes into `out/identify` (or `--out DIR`): `fit` (measured curvature and the
//! identified model driven by the same applied torque), `residuals` (their
//! difference) and `response` (the true loop with the designed gains), each as SVG
//! and PNG; `--docs DIR` writes small copies for the README.
//!
//! ```text
//! cargo run --release --example identify
//! ```

#[path = "common/mod.rs"]
mod common;

use common::{AnyError, Figure, PALETTE, PlotError, Quantity, Run, TimeSeries};
use flexarm::identify::{self, Excitation, Excited, Known, Options, Record};
use flexarm::platform::{PlatformConfig, Rig};
use flexarm::prelude::*;
use flexarm::scenario::Scenario;
use flexarm::stability::design::DesignOptions;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The plant the experiment runs on; only `I_p` and `l` are told to `identify`.
const HIDDEN: SegmentParams =
    SegmentParams { inertia_density: 0.055, damping: 0.35, elastic: 0.95, stiffness: 2.3, length: 0.48 };

/// The V-rate asked of `design`, 1/s.
const RATE: f64 = 5.0;

/// An open-loop replay: the torque logged at the sample times, linear in between.
struct Replay {
    times: Vec<f64>,
    tau: Vec<[f64; 2]>,
}

impl Controller for Replay {
    fn torque(&self, t: f64, _kappa: &[f64], _dkappa: &[f64], _state: &[f64], tau: &mut [f64]) {
        let k = self.times.partition_point(|&s| s <= t).clamp(1, self.times.len() - 1);
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        let u = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        for c in 0..2 {
            tau[c] = (1.0 - u) * self.tau[k - 1][c] + u * self.tau[k][c];
        }
    }
}

/// One panel per component of `series` (label, colour, width, values) against `times`.
struct Lines<'a> {
    title: &'a str,
    y_label: [&'a str; 2],
    times: &'a [f64],
    series: Vec<(&'a str, RGBColor, u32, [Vec<f64>; 2])>,
}

impl Figure for Lines<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 420)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let root = root.titled(self.title, ("sans-serif", 24))?;
        let t_end = self.times.last().copied().unwrap_or(1.0);
        for (c, area) in root.split_evenly((1, 2)).iter().enumerate() {
            let values = self.series.iter().flat_map(|s| s.3[c].iter().copied());
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
            let pad = 0.08 * (hi - lo).max(1e-9);
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(self.y_label[c])
                .label_style(("sans-serif", 14))
                .light_line_style(BLACK.mix(0.06))
                .draw()?;
            for (label, color, width, data) in &self.series {
                let style = color.stroke_width(*width);
                chart
                    .draw_series(LineSeries::new(self.times.iter().copied().zip(data[c].iter().copied()), style))?
                    .label(*label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .draw()?;
        }
        Ok(())
    }
}

fn main() -> Result<(), AnyError> {
    common::register_fonts()?;
    let dir = common::output_dir("identify")?;
    let truth = Arm::new(vec![Segment::new(HIDDEN)?])?;

    // 1. The experiment: PD plus a chirp on the rig, 10 s at 500 Hz.
    let law = PdFeedforward::linear(&truth, 20.0, 2.0, &[Vector2::new(0.3, -0.2)])?;
    let chirp = Excitation::Chirp { amplitude: 3.0, band: [0.2, 6.0], sweep: 10.0, seed: 1 };
    let experiment = Excited::new(law, chirp)?;
    let config = PlatformConfig::default();
    let mut rig = Rig::new(&truth, &experiment, config)?;
    let run =
        Simulation::new(&truth, &NoH, &mut rig).time_span(0.0, 10.0).output_interval(config.sample_period).run()?;
    let record = Record::from_rig(&run.completed()?, rig.samples())?;

    // 2. Identification, with the I_p and l a user measures.
    let known = vec![Known { inertia: HIDDEN.inertia_density, length: HIDDEN.length }];
    let fit = identify::identify(&record, &Options { known, ..Options::default() })?;
    let (e, b) = (fit.estimates[0], fit.bounds[0]);
    let (p, pb) = (e.physical.ok_or("physical estimates")?, b.physical.ok_or("physical box")?);
    let s = truth.segments()[0];
    let ip = s.inertia_density();
    println!("Identification on the emulated rig (10 s chirp at 500 Hz), simultaneous box at 0.95:");
    println!("| coefficient | true | identified | 0.95 box |");
    println!("|---|---|---|---|");
    for (name, t, v, r) in [
        ("p1 = c*/I_p", s.input_gain() / ip, e.p1, b.p1),
        ("p2 = b/I_p", s.damping() / ip, e.p2, b.p2),
        ("p3 = EI*/I_p", s.effective_stiffness() / ip, e.p3, b.p3),
        ("b", s.damping(), p.damping, pb.damping),
        ("c", s.elastic(), p.elastic, pb.elastic),
        ("EI", s.stiffness(), p.stiffness, pb.stiffness),
    ] {
        println!("| {name} | {t:.4} | {v:.4} | [{:.4}, {:.4}] |", r[0], r[1]);
    }
    println!(
        "condition number {:.1}, effective sample count {:.1}; eta0 = {:.3e} (noise floor {:.3e}), eta1 = {:.3e}, \
         eta2 = {:.3e} (h units, pointwise over the visited range only)",
        fit.condition_number, fit.effective_sample_count, fit.eta.eta0, fit.eta.noise_floor, fit.eta.eta1, fit.eta.eta2
    );

    // 3. Design for the identified box (fig5's target, model feedforward on the estimates).
    let mut template = Scenario::built_in("fig5").ok_or("fig5 is built in")?;
    template.segments = 1;
    template.target.kappa.truncate(1);
    let identified = Scenario::identified(&template, &fit)?;
    let design = identified
        .design(&DesignOptions::new(RATE, 200.0, 100.0))?
        .map_err(|r| format!("refused: best rate {}", r.best_rate))?;
    let cert = &design.certificate;
    println!(
        "design at rate {RATE}: k1 = {:.4}, k2 = {:.4}; robust certificate over the box: {} with V-rate {:.4} over {} cells",
        design.k1,
        design.k2,
        if cert.certified { "certified" } else { "NOT certified" },
        cert.rate,
        cert.cells.len()
    );

    // 4. The true plant's loop with the designed law (its feedforward from the estimates).
    let designed = identified.with_gains(design.k1, design.k2).prepare()?;
    let target = designed.target.clone();
    let mut designed_law = designed.controller;
    let response = Simulation::new(&truth, &NoH, &mut designed_law)
        .time_span(0.0, 3.0)
        .output_interval(2e-3)
        .run()?
        .completed()?;
    let plant = [("damping", s.damping()), ("elastic", s.elastic()), ("stiffness", s.stiffness())];
    let cell = cert
        .cells
        .iter()
        .find(|c| plant.iter().all(|(k, v)| c.cell.get(*k).is_none_or(|r| r[0] <= *v && *v <= r[1])))
        .ok_or("the true plant lies outside the identified box")?;
    let v = |y: &[f64]| -> f64 {
        (0..2)
            .map(|c| {
                let q = cell.p[0][c];
                let (z, dz) = (y[c] - cell.center[0][c], y[2 + c]);
                q[0][0] * z * z + 2.0 * q[0][1] * z * dz + q[1][1] * dz * dz
            })
            .sum()
    };
    let v0 = v(response.state(0));
    let ratio = (0..response.len())
        .map(|k| v(response.state(k)) / (cell.gain * (-cell.rate * response.times()[k]).exp() * v0 + cell.v_inf))
        .fold(0.0, f64::max);
    print!("{}", common::summary("True plant, designed gains", &response, &target)?);
    println!("largest V(t) / bound(t) along the true run, in the true plant's cell: {ratio:.4}");

    // 5. Figures: the fit (the identified model driven by the applied torque), its residuals,
    //    the final response.
    let model = Arm::new(vec![Segment::new(identified.plant)?])?;
    let times = record.times().to_vec();
    let mut replay = Replay {
        times: times.clone(),
        tau: (0..times.len()).map(|k| [record.column(2, 0)[k], record.column(2, 1)[k]]).collect(),
    };
    let initial = ArmState::new(
        &[Vector2::new(record.column(0, 0)[0], record.column(0, 1)[0])],
        &[Vector2::new(record.column(1, 0)[0], record.column(1, 1)[0])],
    )?;
    let replayed = Simulation::new(&model, &NoH, &mut replay)
        .time_span(times[0], *times.last().ok_or("samples")?)
        .output_interval(config.sample_period)
        .initial_state(initial)
        .run()?
        .completed()?;
    let n = times.len().min(replayed.len());
    let measured: [Vec<f64>; 2] = std::array::from_fn(|c| record.column(0, c)[..n].to_vec());
    let modelled: [Vec<f64>; 2] = std::array::from_fn(|c| (0..n).map(|k| replayed.state(k)[c]).collect());
    let residual: [Vec<f64>; 2] = std::array::from_fn(|c| (0..n).map(|k| measured[c][k] - modelled[c][k]).collect());
    let fit_figure = Lines {
        title: "Identification: measured curvature and the identified model under the applied torque",
        y_label: ["κ_θ (1/m)", "κ_q (1/m)"],
        times: &times[..n],
        series: vec![("measured (rig)", PALETTE[0], 1, measured), ("identified model", PALETTE[1], 2, modelled)],
    };
    let residual_figure = Lines {
        title: "Residual: measured minus identified model",
        y_label: ["κ_θ residual (1/m)", "κ_q residual (1/m)"],
        times: &times[..n],
        series: vec![("residual", PALETTE[2], 1, residual)],
    };
    let runs = [Run { label: "true plant, designed gains".into(), trajectory: &response, color: PALETTE[0], width: 2 }];
    let response_figure = TimeSeries {
        title: "The true plant with gains designed for the identified box".into(),
        runs: &runs,
        target: &target,
        quantity: Quantity::Curvature,
    };
    let mut files = common::save(&fit_figure, &dir, "fit")?;
    files.extend(common::save(&residual_figure, &dir, "residuals")?);
    files.extend(common::save(&response_figure, &dir, "response")?);
    files.extend(common::docs_copies(&dir, "identify", &["fit", "response"], 900)?);
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
