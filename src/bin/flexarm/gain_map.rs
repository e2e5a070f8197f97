//! `gain-map`: the three checks over a grid of gains.

use std::io::{IsTerminal, Write};
use std::path::Path;

use flexarm::Error;
use flexarm::stability::{GainMap, gain_grid};

use crate::certify::certifier;
use crate::{Failure, bad, create, load, to_stdout};

/// Gain values parsed from `MIN:MAX:STEPS`.
#[derive(Debug, Clone)]
pub(crate) struct GainGrid(pub(crate) Vec<f64>);

/// `MIN:MAX:STEPS` → `STEPS` evenly spaced values from `MIN` to `MAX` ([`gain_grid`]).
pub(crate) fn parse_grid(text: &str) -> Result<GainGrid, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let [lo, hi, n] = parts[..] else { return Err(format!("expected MIN:MAX:STEPS, got `{text}`")) };
    let num = |s: &str| s.trim().parse::<f64>().map_err(|_| format!("`{s}` is not a number"));
    let (lo, hi) = (num(lo)?, num(hi)?);
    let n: usize = n.trim().parse().map_err(|_| format!("STEPS `{n}` is not a whole number"))?;
    gain_grid(lo, hi, n).map(GainGrid)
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
