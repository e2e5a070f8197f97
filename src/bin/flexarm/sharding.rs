//! What `montecarlo` and `gain-map` share: the sharding options, the CSV sink and the
//! progress bar.

use std::io::{BufWriter, IsTerminal, StdoutLock, Write};
use std::num::NonZeroUsize;
use std::path::Path;

use flexarm::study::{self, Manifest, Resume, Shard, StudyError};

use crate::{Failure, bad, create};

/// How a study is split and run.
#[derive(clap::Args)]
pub(crate) struct Sharding {
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub(crate) threads: Option<NonZeroUsize>,
    /// Run only the work items i with i mod N = K (K/N, 0 <= K < N), or take K and N from
    /// the array job's variables (auto: Slurm, AWS Batch, Kubernetes). Needs --out; the
    /// manifest is written beside it.
    #[arg(long, allow_hyphen_values = true)]
    pub(crate) shard: Option<String>,
    /// Redo a shard whose output is already complete.
    #[arg(long)]
    pub(crate) force: bool,
}

impl Sharding {
    /// The worker threads as the library takes them (`None`: rayon's global pool).
    pub(crate) fn threads(&self) -> Option<usize> {
        self.threads.map(usize::from)
    }

    /// The shard to run and where its output and manifest go: `None` for an unsharded run.
    pub(crate) fn resolve<'a>(&self, out: Option<&'a Path>) -> Result<Option<(Shard, &'a Path)>, Failure> {
        let Some(spec) = &self.shard else {
            if self.force {
                return Err(bad("`--force` only applies with `--shard`"));
            }
            return Ok(None);
        };
        let shard = Shard::parse(spec, |name| std::env::var(name).ok()).map_err(study_failure)?;
        let out = out.ok_or_else(|| bad("`--shard` needs `--out FILE`: the shard's manifest goes beside it"))?;
        Ok(Some((shard, out)))
    }

    /// `Ok(true)` when the shard's output is complete and nothing is to be done (said on
    /// standard error).
    pub(crate) fn already_done(
        &self,
        sharded: Option<(Shard, &Path)>,
        manifest: Option<&Manifest>,
    ) -> Result<bool, Failure> {
        let (Some((shard, out)), Some(m)) = (sharded, manifest) else { return Ok(false) };
        match study::resume(out, m, self.force).map_err(study_failure)? {
            Resume::Complete => {
                eprintln!(
                    "flexarm: {}: shard {shard} is complete ({} rows, manifest beside it); --force redoes it",
                    out.display(),
                    m.rows
                );
                Ok(true)
            }
            Resume::Redo => Ok(false),
        }
    }
}

pub(crate) fn study_failure(e: StudyError) -> Failure {
    bad(e.to_string())
}

/// A progress bar on standard error for `len` work items, if it is a terminal.
pub(crate) struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    pub(crate) fn new(len: usize) -> Self {
        Progress(std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(len as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {per_sec} eta {eta}") {
                bar.set_style(style);
            }
            bar
        }))
    }

    /// One more item done (from any thread).
    pub(crate) fn tick(&self) {
        if let Some(bar) = &self.0 {
            bar.inc(1);
        }
    }

    /// Removes the bar.
    pub(crate) fn finish(self) {
        if let Some(bar) = self.0 {
            bar.finish_and_clear();
        }
    }
}

/// The CSV sink of a study: `--out FILE` (created when opened, so an unwritable path fails
/// before the work) or standard output, whose reader may go away (`| head`): that is
/// remembered, so the tool ends quietly instead of reporting a write error.
pub(crate) enum CsvSink {
    File { out: BufWriter<std::fs::File>, name: String },
    Stdout { out: BufWriter<StdoutLock<'static>>, closed: bool },
}

impl CsvSink {
    pub(crate) fn open(out: Option<&Path>) -> Result<Self, Failure> {
        Ok(match out {
            Some(path) => CsvSink::File { out: BufWriter::new(create(path)?), name: path.display().to_string() },
            None => CsvSink::Stdout { out: BufWriter::new(std::io::stdout().lock()), closed: false },
        })
    }

    /// The name for messages.
    pub(crate) fn name(&self) -> String {
        match self {
            CsvSink::File { name, .. } => name.clone(),
            CsvSink::Stdout { .. } => "<stdout>".to_owned(),
        }
    }

    /// Whether standard output was closed by its reader.
    pub(crate) fn closed(&self) -> bool {
        matches!(self, CsvSink::Stdout { closed: true, .. })
    }

    fn io<T>(&mut self, op: impl FnOnce(&mut dyn Write) -> std::io::Result<T>) -> std::io::Result<T> {
        match self {
            CsvSink::File { out, .. } => op(out),
            CsvSink::Stdout { out, closed } => op(out).inspect_err(|e| {
                *closed |= e.kind() == std::io::ErrorKind::BrokenPipe;
            }),
        }
    }
}

impl Write for CsvSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.io(|out| out.write(buf))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.io(|out| out.flush())
    }
}
