//! `gain-map`: the three checks over a grid of gains, on all cores, sharded on request.

use std::io::Write;
use std::path::Path;

use flexarm::model::UncertaintyBound;
use flexarm::scenario::{Prepared, Scenario};
use flexarm::stability::{ConfiguredPoint, GainMap, gain_grid};
use flexarm::study::{self, Manifest, Shard, StudyError, StudyKind};

use crate::certify::certifier;
use crate::sharding::{CsvSink, Progress, Sharding, study_failure};
use crate::{Failure, bad, load};

/// Gain values parsed from `MIN:MAX:STEPS`, with the text (recorded in shard manifests).
#[derive(Debug, Clone)]
pub(crate) struct GainGrid {
    spec: String,
    values: Vec<f64>,
}

/// `MIN:MAX:STEPS` → `STEPS` evenly spaced values from `MIN` to `MAX` ([`gain_grid`]).
pub(crate) fn parse_grid(text: &str) -> Result<GainGrid, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let [lo, hi, n] = parts[..] else { return Err(format!("expected MIN:MAX:STEPS, got `{text}`")) };
    let num = |s: &str| s.trim().parse::<f64>().map_err(|_| format!("`{s}` is not a number"));
    let (lo, hi) = (num(lo)?, num(hi)?);
    let n: usize = n.trim().parse().map_err(|_| format!("STEPS `{n}` is not a whole number"))?;
    Ok(GainGrid { spec: text.to_owned(), values: gain_grid(lo, hi, n)? })
}

pub(crate) fn gain_map(
    spec: &str,
    k1: &GainGrid,
    k2: &GainGrid,
    out: Option<&Path>,
    sharding: &Sharding,
) -> Result<(), Failure> {
    let loaded = load(spec)?;
    loaded.scenario.check_gain_map().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let as_json = out.is_some_and(|p| p.extension().is_some_and(|e| e == "json"));
    if as_json && (sharding.shard.is_some() || sharding.force) {
        return Err(bad("`--shard` writes CSV rows to merge: use an --out that does not end in .json"));
    }
    let sharded = sharding.resolve(out)?;
    let shard = sharded.map_or(Shard::ALL, |s| s.0);
    let items = k1.values.len() * k2.values.len();
    let kind = StudyKind::GainMap { k1: k1.spec.clone(), k2: k2.spec.clone() };
    let manifest = sharded.map(|(shard, _)| Manifest::new(kind, &loaded.scenario, shard, items));
    if sharding.already_done(sharded, manifest.as_ref())? {
        return Ok(());
    }
    let (certifier, prepared) = certifier(&loaded)?;
    note_what_the_idealised_columns_cover(&loaded.origin, &loaded.scenario, &prepared)?;
    let (k1, k2) = (&k1.values[..], &k2.values[..]);
    let scenario = &loaded.scenario;
    let mut sink = CsvSink::open(out)?;
    let (name, progress) = (sink.name(), Progress::new(shard.len(items)));
    let written = if as_json {
        json_map(scenario, certifier.bound(), k1, k2, &progress, &mut sink, &name)
    } else {
        scenario.write_gain_map_csv(k1, k2, shard, sharding.threads(), &mut sink, &name, || progress.tick())
    };
    progress.finish();
    if sink.closed() {
        // The reader has gone (`| head`): it wanted no more rows.
        return Ok(());
    }
    written.map_err(|e| match e {
        // `parse_grid` admits only finite gains >= 0, so a point's error is about the scenario.
        StudyError::Item { index, message } => bad(format!(
            "{}: at k1 = {}, k2 = {}: {message}",
            loaded.origin,
            k1[index / k2.len()],
            k2[index % k2.len()]
        )),
        other => study_failure(other),
    })?;
    drop(sink);
    if let (Some((_, out)), Some(m)) = (sharded, &manifest) {
        study::write_manifest(out, m).map_err(study_failure)?;
    }
    Ok(())
}

/// One line on standard error when the idealised columns (`printed` … `best_method`) are not
/// about the loop as configured: which of their assumptions it breaks, and where its own
/// certificate is (`configured_rate`). Decided at the scenario's gains; the per-point
/// `applies_to_configured_loop` column decides it at each point.
fn note_what_the_idealised_columns_cover(
    origin: &str,
    scenario: &Scenario,
    prepared: &Prepared,
) -> Result<(), Failure> {
    let failed = |e: flexarm::Error| bad(format!("{origin}: {e}"));
    let loop_certifier = prepared.loop_certifier().map_err(failed)?;
    let violated = ConfiguredPoint::idealised_violations(&loop_certifier).map_err(failed)?;
    let boxed = prepared.parameter_box.is_some();
    let own = if boxed { "robust certificate over the parameter box" } else { "loop certificate" };
    let scope = match (violated.is_empty(), boxed) {
        (true, false) => None,
        (true, true) => Some("are about the nominal plant only".to_owned()),
        (false, _) => Some(format!("assume {}, which the configured loop does not meet", violated.join(", "))),
    };
    if let Some(scope) = scope {
        eprintln!(
            "flexarm: {origin}: the idealised columns (printed to best_method) {scope}; the run's own {own} is \
             configured_rate (or configured_refusal)"
        );
    }
    note_a_fixed_step(origin, scenario, prepared);
    Ok(())
}

/// One line on standard error when the scenario integrates with a fixed step: the
/// certificates are about the exact flow, and the step is checked only for linear
/// stability on the loop's linear part ([`LoopCertifier::fixed_step_leaves_the_flow`],
/// which refuses a certificate the step fails), not for following the flow.
///
/// [`LoopCertifier::fixed_step_leaves_the_flow`]: flexarm::stability::LoopCertifier::fixed_step_leaves_the_flow
pub(crate) fn note_a_fixed_step(origin: &str, scenario: &Scenario, prepared: &Prepared) {
    let spec = &scenario.integrator;
    if spec.method.is_fixed_step() {
        eprintln!(
            "flexarm: {origin}: the certificates are about the exact flow; the configured fixed-step {} at \
             dt = {} s is checked only for stability on the loop's linear part (failing it refuses the loop \
             certificate), not for following the flow",
            prepared.integrator.name(),
            spec.dt
        );
    }
}

/// The whole map as JSON (one document, so neither sharded nor streamed), a row of `k1` at
/// a time.
fn json_map(
    scenario: &Scenario,
    bound: UncertaintyBound,
    k1: &[f64],
    k2: &[f64],
    progress: &Progress,
    sink: &mut CsvSink,
    name: &str,
) -> Result<(), StudyError> {
    let mut points = Vec::with_capacity(k1.len() * k2.len());
    for (i, &a) in k1.iter().enumerate() {
        let row = scenario
            .gain_map(&[a], k2)
            .map_err(|e| StudyError::Item { index: i * k2.len(), message: e.to_string() })?;
        points.extend(row.points);
        (0..k2.len()).for_each(|_| progress.tick());
    }
    let map = GainMap { bound, k1: k1.to_vec(), k2: k2.to_vec(), points };
    let text = serde_json::to_string_pretty(&map).unwrap_or_default();
    sink.write_all(text.as_bytes())
        .and_then(|()| sink.flush())
        .map_err(|e| StudyError::Io { path: name.to_owned(), message: format!("cannot write: {e}") })
}
