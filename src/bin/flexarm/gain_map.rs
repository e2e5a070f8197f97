//! `gain-map`: the three checks over a grid of gains.

use std::io::{IsTerminal, Write};
use std::path::Path;

use flexarm::Error;
use flexarm::stability::GainMap;

use crate::certify::certifier;
use crate::{Failure, bad, create, load, to_stdout};

/// Most values on one axis of a gain grid.
const MAX_GRID_STEPS: usize = 10_000;

/// Gain values parsed from `MIN:MAX:STEPS`.
#[derive(Debug, Clone)]
pub(crate) struct GainGrid(pub(crate) Vec<f64>);

/// `MIN:MAX:STEPS` → `STEPS` evenly spaced values from `MIN` to `MAX`.
pub(crate) fn parse_grid(text: &str) -> Result<GainGrid, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let [lo, hi, n] = parts[..] else { return Err(format!("expected MIN:MAX:STEPS, got `{text}`")) };
    let num = |s: &str| s.trim().parse::<f64>().map_err(|_| format!("`{s}` is not a number"));
    let (lo, hi) = (num(lo)?, num(hi)?);
    let n: usize = n.trim().parse().map_err(|_| format!("STEPS `{n}` is not a whole number"))?;
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi >= lo) {
        return Err(format!("need finite 0 <= MIN <= MAX, got {lo}:{hi}"));
    }
    if n == 0 || n > MAX_GRID_STEPS || (n == 1 && hi != lo) {
        return Err(format!("STEPS must be 1..={MAX_GRID_STEPS} (1 only when MIN = MAX), got {n}"));
    }
    Ok(GainGrid((0..n).map(|i| grid_point(lo, hi, i, n)).collect()))
}

/// Value `i` of `n >= 1` evenly spaced values from `lo` to `hi` (finite, `0 <= lo <= hi`),
/// ends exact. Where `(hi - lo) * i` is finite this is `lo + (hi - lo) * i / (n - 1)` as
/// before, so ordinary grids keep their values bit for bit (one rounding when the product is
/// exact); where it would overflow (`0:1e308:3`) the fraction `i / (n - 1)` is applied first.
/// The result never leaves `[lo, hi]`.
fn grid_point(lo: f64, hi: f64, i: usize, n: usize) -> f64 {
    if n == 1 || i == 0 {
        return lo;
    }
    if i == n - 1 {
        return hi;
    }
    let (d, i, m) = (hi - lo, i as f64, (n - 1) as f64);
    let step = if (d * i).is_finite() { d * i / m } else { d * (i / m) };
    (lo + step).clamp(lo, hi)
}

pub(crate) fn gain_map(spec: &str, k1: &[f64], k2: &[f64], out: Option<&Path>) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let (certifier, prepared) = certifier(&loaded)?;
    let bound = certifier.bound();
    let progress = std::io::stderr().is_terminal();
    // `parse_grid` admits only finite gains >= 0, so an error here is about the scenario.
    let failed_at = |i: usize, e: Error| bad(format!("{}: at k1 = {}: {e}", loaded.origin, k1[i]));
    let mut points = Vec::with_capacity(k1.len() * k2.len());
    let mut sink = out.map(create).transpose()?;
    for (i, &a) in k1.iter().enumerate() {
        let row = GainMap::compute(&prepared.arm, bound, &[a], k2).map_err(|e| failed_at(i, e))?;
        points.extend(row.points);
        if progress {
            let done = (i + 1) * 40 / k1.len();
            eprint!("\r[{}{}] {}/{} rows", "#".repeat(done), " ".repeat(40 - done), i + 1, k1.len());
        }
    }
    if progress {
        eprintln!();
    }
    let map = GainMap { bound, k1: k1.to_vec(), k2: k2.to_vec(), points };
    let as_json = out.is_some_and(|p| p.extension().is_some_and(|e| e == "json"));
    let text = if as_json { serde_json::to_string_pretty(&map).unwrap_or_default() } else { map.to_csv() };
    match (out, sink.as_mut()) {
        (Some(path), Some(file)) => {
            file.write_all(text.as_bytes()).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
        }
        _ => to_stdout(|out| out.write_all(text.as_bytes())),
    }
}
