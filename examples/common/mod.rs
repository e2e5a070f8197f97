//! Command-line handling and output shared by the `fig5`, `fig6` and `platform` examples
//! (and by `tests/it/figures.rs`, which checks the files they write). The figures
//! themselves are the crate's [`flexarm::plots`], re-exported here.
#![allow(dead_code)]

use std::error::Error;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use flexarm::Trajectory;
use flexarm::model::Arm;
use flexarm::paper::StepMetrics;
pub use flexarm::plots::*;
use nalgebra::Vector2;

/// Any error of the examples.
pub type AnyError = Box<dyn Error>;

/// The output folder: `--out DIR` if given, else `out/<name>`; created if missing.
pub fn output_dir(name: &str) -> Result<PathBuf, AnyError> {
    let dir = match flag_value("--out")? {
        Some(d) => PathBuf::from(d),
        None => Path::new("out").join(name),
    };
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// The value after `flag` on the command line (`--flag VALUE`), if the flag was given.
pub fn flag_value(flag: &str) -> Result<Option<String>, AnyError> {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == flag) {
        Some(i) => Ok(Some(args.get(i + 1).ok_or(format!("{flag} needs a value"))?.clone())),
        None => Ok(None),
    }
}

/// With `--docs DIR`: writes downscaled copies (`width` pixels wide) of the PNG figures
/// `stems` from `dir` into `DIR` as `<prefix>-<stem>.png`, for the README.
pub fn docs_copies(dir: &Path, prefix: &str, stems: &[&str], width: u32) -> Result<Vec<PathBuf>, AnyError> {
    let Some(docs) = flag_value("--docs")? else { return Ok(Vec::new()) };
    let docs = PathBuf::from(docs);
    std::fs::create_dir_all(&docs)?;
    let mut written = Vec::new();
    for stem in stems {
        let img = image::open(dir.join(format!("{stem}.png")))?;
        let height = (img.height() as f64 * width as f64 / img.width() as f64).round() as u32;
        let small = img.resize_exact(width, height, image::imageops::FilterType::Triangle).to_rgba8();
        // A 64-colour palette keeps the copies small enough to commit.
        let quant = color_quant::NeuQuant::new(10, 64, small.as_raw());
        let indices: Vec<u8> = small.pixels().map(|p| quant.index_of(&p.0) as u8).collect();
        let path = docs.join(format!("{prefix}-{stem}.png"));
        let file = std::io::BufWriter::new(std::fs::File::create(&path)?);
        let mut encoder = png::Encoder::new(file, width, height);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(quant.color_map_rgb());
        encoder.set_compression(png::Compression::Best);
        encoder.write_header()?.write_image_data(&indices)?;
        written.push(path);
    }
    Ok(written)
}

/// Whether `flag` was passed on the command line.
pub fn has_flag(flag: &str) -> bool {
    std::env::args().any(|a| a == flag)
}

/// Writes each run as a CSV in the format of [`flexarm::csv`] (the command-line tool's):
/// the first run to `run.csv`, the others to `run-2.csv`, `run-3.csv`, ….
pub fn write_csvs(dir: &Path, arm: &Arm, runs: &[Run<'_>]) -> Result<Vec<PathBuf>, AnyError> {
    let mut files = Vec::new();
    for (k, run) in runs.iter().enumerate() {
        let path = if k == 0 { dir.join("run.csv") } else { dir.join(format!("run-{}.csv", k + 1)) };
        let file = std::io::BufWriter::new(std::fs::File::create(&path)?);
        flexarm::csv::write(arm, run.trajectory, file)?;
        files.push(path);
    }
    Ok(files)
}

/// The curvatures each segment ends at, beside its target, one line per segment.
pub fn final_curvatures(trajectory: &Trajectory, target: &[Vector2<f64>]) -> String {
    let last = trajectory.len() - 1;
    let mut s = String::new();
    for (i, goal) in target.iter().enumerate() {
        let k = trajectory.kappa(last, i);
        let _ = writeln!(
            s,
            "  segment {}: kappa = ({:+.9}, {:+.9}) 1/m, target ({:+.9}, {:+.9})",
            i + 1,
            k.x,
            k.y,
            goal.x,
            goal.y
        );
    }
    s
}

/// The per-segment step-response summary (2% settling time, overshoot, final error).
pub fn summary(label: &str, trajectory: &Trajectory, target: &[Vector2<f64>]) -> Result<String, AnyError> {
    let metrics = StepMetrics::of_trajectory(trajectory, target)?;
    let mut s = format!("{label}:\n");
    for (i, pair) in metrics.iter().enumerate() {
        for (m, name) in pair.iter().zip(["κ_θ", "κ_q"]) {
            let settle = m.settling_time.map_or_else(|| "not settled".to_string(), |t| format!("{t:.3} s"));
            writeln!(
                s,
                "  segment {} {name}: target {:+.6} 1/m, 2% settling {settle}, overshoot {:.2}%, final error {:.3e} 1/m",
                i + 1,
                m.target,
                100.0 * m.overshoot,
                m.final_error
            )?;
        }
    }
    Ok(s)
}

/// Writes the CSVs and the four figures (curvature, torque, backbone, tip path) of `runs`
/// into `dir`; the backbone figure shows the first run. Returns every file written.
pub fn write_all(
    dir: &Path,
    title: &str,
    arm: &Arm,
    runs: &[Run<'_>],
    target: &[Vector2<f64>],
    instants: &[f64],
) -> Result<Vec<PathBuf>, AnyError> {
    let mut files = write_csvs(dir, arm, runs)?;
    files.extend(flexarm::plots::write_figures(dir, title, arm, runs, target, instants)?);
    Ok(files)
}
