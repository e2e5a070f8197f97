//! `merge`: shard outputs back into the bytes of the unsharded run, after checking their
//! manifests.

use std::path::{Path, PathBuf};

use flexarm::montecarlo::{Row, Summary};
use flexarm::study::{self, Manifest, StudyError, StudyKind};

use crate::montecarlo::write_summary;
use crate::sharding::study_failure;
use crate::{Failure, bad, create};

pub(crate) fn merge(out: &Path, files: &[PathBuf], summary_file: Option<&Path>) -> Result<(), Failure> {
    if let Some(f) = files.iter().find(|f| f.as_path() == out) {
        return Err(bad(format!("{}: the merged output cannot be one of the shard files", f.display())));
    }
    // The first manifest says whether rows are Monte Carlo runs (to summarise); merge
    // checks every manifest, this one included, before a byte is written.
    let first = files.first().map(|f| Manifest::read_beside(f)).transpose().map_err(study_failure)?.flatten();
    let is_montecarlo = first.is_some_and(|m| matches!(m.study, StudyKind::Montecarlo { .. }));
    let mut summary = Summary::default();
    let mut sink = std::io::BufWriter::new(create(out)?);
    let merged = study::merge(files, &mut sink, |line| {
        if is_montecarlo {
            let row = Row::from_csv(line).map_err(|e| StudyError::Merge(format!("a row cannot be read: {e}")))?;
            summary.add(&row);
        }
        Ok(())
    });
    drop(sink);
    if let Err(e) = merged {
        // Never leave a file that looks like a (smaller) merged study.
        let _ = std::fs::remove_file(out);
        return Err(study_failure(e));
    }
    if is_montecarlo { write_summary(&summary, summary_file) } else { Ok(()) }
}
