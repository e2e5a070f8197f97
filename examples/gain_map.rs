//! The (K1, K2) gain map of the default plant (docs/theory.md §1) under the sanity-case
//! uncertainty `Both(η1 = 1.0, η2 = 0.3)` (or `Sum` with `--sum`): per grid point, whether
//! the printed conditions (16)–(18) admit a witness, and the corrected and tight guaranteed
//! V-rates.
//!
//! ```text
//! cargo run --release --example gain_map -- [--sum] [OUT_DIR]
//! ```
//!
//! Writes `gain_map.json` (the serde [`GainMap`]), `gain_map.csv` and `gain_map.svg` (best
//! sound rate as colour; a cross where only the printed conditions "certify", a dot where
//! the corrected check also certifies) to `OUT_DIR` (default `target/gain_map`).

use std::error::Error;
use std::path::PathBuf;

use flexarm::prelude::*;
use flexarm::stability::{GainMap, Method};
use plotters::prelude::*;

fn main() -> Result<(), Box<dyn Error>> {
    let mut sum = false;
    let mut out = PathBuf::from("target/gain_map");
    for a in std::env::args().skip(1) {
        if a == "--sum" {
            sum = true;
        } else {
            out = PathBuf::from(a);
        }
    }
    std::fs::create_dir_all(&out)?;
    let arm = Arm::paper(2)?;
    let bound = if sum { UncertaintyBound::sum(1.0, 0.3)? } else { UncertaintyBound::both(1.0, 0.3)? };
    let k1: Vec<f64> = (0..=24).map(|i| 2.5 * i as f64).collect();
    let k2: Vec<f64> = (0..=20).map(|j| 1.25 * j as f64).collect();
    let map = GainMap::compute(&arm, bound, &k1, &k2)?;
    std::fs::write(out.join("gain_map.json"), serde_json::to_string_pretty(&map)?)?;
    std::fs::write(out.join("gain_map.csv"), map.to_csv())?;
    plot(&map, &out.join("gain_map.svg"))?;
    let best = map.points.iter().max_by(|a, b| a.best_rate.total_cmp(&b.best_rate)).ok_or("empty grid")?;
    let count = |f: &dyn Fn(&flexarm::stability::GainPoint) -> bool| map.points.iter().filter(|p| f(p)).count();
    println!(
        "{} points: printed {} | corrected {} | tight {} | best V-rate {:.3} at k1 = {}, k2 = {} ({:?})",
        map.points.len(),
        count(&|p| p.printed),
        count(&|p| p.corrected_rate.is_some()),
        count(&|p| p.tight_rate.is_some()),
        best.best_rate,
        best.k1,
        best.k2,
        best.best_method.unwrap_or(Method::Tight)
    );
    println!("wrote {}", out.display());
    Ok(())
}

fn plot(map: &GainMap, path: &std::path::Path) -> Result<(), Box<dyn Error>> {
    let root = SVGBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (k1_max, k2_max) = (map.k1.last().copied().unwrap_or(1.0), map.k2.last().copied().unwrap_or(1.0));
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("certified V-rate, {:?} bound", map.bound.class()), ("sans-serif", 22))
        .margin(20)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-1.0..k1_max + 1.0, -0.5..k2_max + 0.5)?;
    chart.configure_mesh().x_desc("k1").y_desc("k2").draw()?;
    let r_max = map.points.iter().map(|p| p.best_rate).fold(1e-12, f64::max);
    chart.draw_series(map.points.iter().map(|p| {
        let colour = if p.best_rate > 0.0 {
            let x = (p.best_rate / r_max).clamp(0.0, 1.0);
            // Dark blue (slow) to yellow (fast).
            RGBColor((30.0 + 225.0 * x) as u8, (30.0 + 200.0 * x) as u8, (140.0 * (1.0 - x)) as u8).filled()
        } else {
            RGBColor(200, 200, 200).filled()
        };
        Circle::new((p.k1, p.k2), 8, colour)
    }))?;
    chart.draw_series(
        map.points
            .iter()
            .filter(|p| p.printed && p.best_rate == 0.0)
            .map(|p| Cross::new((p.k1, p.k2), 4, RED.stroke_width(2))),
    )?;
    chart.draw_series(
        map.points.iter().filter(|p| p.corrected_rate.is_some()).map(|p| Circle::new((p.k1, p.k2), 2, BLACK.filled())),
    )?;
    root.present()?;
    Ok(())
}
