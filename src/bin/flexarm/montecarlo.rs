//! `montecarlo`: a scenario's Monte Carlo study as CSV rows, then its summary.

use std::path::{Path, PathBuf};

use flexarm::montecarlo::{MonteCarlo, Summary};
use flexarm::study::{self, Manifest, Shard, StudyKind};

use crate::sharding::{CsvSink, Progress, Sharding, study_failure};
use crate::{Failure, bad, load};

/// The options of `flexarm montecarlo`.
pub(crate) struct MonteCarloArgs {
    pub(crate) scenario: String,
    pub(crate) runs: usize,
    pub(crate) seed: u64,
    pub(crate) spread: f64,
    pub(crate) out: Option<PathBuf>,
    pub(crate) summary: Option<PathBuf>,
    pub(crate) sharding: Sharding,
}

pub(crate) fn montecarlo(a: MonteCarloArgs) -> Result<(), Failure> {
    let loaded = load(&a.scenario)?;
    let study = MonteCarlo::new(loaded.scenario.clone(), a.runs, a.seed)
        .map_err(|e| loaded.invalid(&e.key, &e.message))?
        .with_spread(a.spread)
        .map_err(|_| bad(format!("`--spread` = {}: must be in [0, 1) (a factor must stay positive)", a.spread)))?;
    let sharded = a.sharding.resolve(a.out.as_deref())?;
    let shard = sharded.map_or(Shard::ALL, |s| s.0);
    let kind = StudyKind::Montecarlo { runs: a.runs, seed: a.seed, spread: a.spread };
    let manifest = sharded.map(|(shard, _)| Manifest::new(kind, &loaded.scenario, shard, a.runs));
    if a.sharding.already_done(sharded, manifest.as_ref())? {
        return Ok(());
    }
    // The loop certificate's check of a fixed step, over the study's box: a run the steps
    // carry off its decaying flow gives a finite row that says nothing of the loop.
    if let Some(notice) = study.fixed_step_notice() {
        let kind = if notice.warning { "warning" } else { "note" };
        eprintln!("flexarm: {}: {kind}: {}", loaded.origin, notice.message);
    }
    let mut sink = CsvSink::open(a.out.as_deref())?;
    let (name, progress) = (sink.name(), Progress::new(shard.len(a.runs)));
    let written = study.write_csv(shard, a.sharding.threads(), &mut sink, &name, || progress.tick());
    progress.finish();
    if sink.closed() {
        // The reader has gone (`| head`): it wanted no more rows, and no summary.
        return Ok(());
    }
    let summary = written.map_err(study_failure)?;
    drop(sink);
    if let (Some((_, out)), Some(m)) = (sharded, &manifest) {
        study::write_manifest(out, m).map_err(study_failure)?;
    }
    write_summary(&summary, a.summary.as_deref())
}

/// The Monte Carlo summary: JSON to `--summary FILE`, or text on standard error.
pub(crate) fn write_summary(summary: &Summary, file: Option<&Path>) -> Result<(), Failure> {
    match file {
        Some(path) => {
            let text = serde_json::to_string_pretty(&summary.report()).unwrap_or_default() + "\n";
            std::fs::write(path, text).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
        }
        None => {
            eprint!("{}", summary.to_text());
            Ok(())
        }
    }
}
