//! Shard manifests, resume and merge.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Shard, StudyError};
use crate::scenario::Scenario;

/// The study a shard belongs to: its subcommand and every option that changes a row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "subcommand", rename_all = "kebab-case", deny_unknown_fields)]
pub enum StudyKind {
    /// `flexarm montecarlo`.
    Montecarlo {
        /// `--runs`.
        runs: usize,
        /// `--seed`, the master seed.
        seed: u64,
        /// `--spread`.
        spread: f64,
    },
    /// `flexarm gain-map`.
    GainMap {
        /// `--k1` as given (`MIN:MAX:STEPS`).
        k1: String,
        /// `--k2` as given.
        k2: String,
    },
}

impl StudyKind {
    /// The options as `(name, value)` pairs, for messages.
    fn options(&self) -> BTreeMap<&'static str, String> {
        match self {
            StudyKind::Montecarlo { runs, seed, spread } => {
                BTreeMap::from([("runs", runs.to_string()), ("seed", seed.to_string()), ("spread", spread.to_string())])
            }
            StudyKind::GainMap { k1, k2 } => BTreeMap::from([("k1", k1.clone()), ("k2", k2.clone())]),
        }
    }

    /// The CSV header the study's rows are written under.
    fn header(&self) -> &'static str {
        match self {
            StudyKind::Montecarlo { .. } => crate::montecarlo::Row::CSV_HEADER,
            StudyKind::GainMap { .. } => crate::stability::GainMap::CONFIGURED_CSV_HEADER,
        }
    }

    fn subcommand(&self) -> &'static str {
        match self {
            StudyKind::Montecarlo { .. } => "montecarlo",
            StudyKind::GainMap { .. } => "gain-map",
        }
    }
}

/// What one shard ran, written beside its output as `FILE.manifest.json`, after the rows:
/// a shard without one is incomplete.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The version of flexarm that wrote the rows.
    pub flexarm_version: String,
    /// The subcommand and its study options.
    pub study: StudyKind,
    /// [`scenario_hash`] of the scenario.
    pub scenario_hash: String,
    /// `K/N`.
    pub shard: Shard,
    /// Work items in the whole study.
    pub items: usize,
    /// Rows in this shard's file (its items).
    pub rows: usize,
    /// The CSV header the rows are written under: a shard written with other columns (by
    /// an earlier flexarm of the same version number, whose manifest has none) is not
    /// this study's, so it is redone rather than taken as complete.
    #[serde(default)]
    pub columns: String,
}

impl Manifest {
    /// The manifest of `shard` of `study` (of `items` work items) on `scenario`, by this
    /// version of flexarm.
    pub fn new(study: StudyKind, scenario: &Scenario, shard: Shard, items: usize) -> Self {
        Manifest {
            flexarm_version: env!("CARGO_PKG_VERSION").to_owned(),
            columns: study.header().to_owned(),
            study,
            scenario_hash: scenario_hash(scenario),
            shard,
            items,
            rows: shard.len(items),
        }
    }

    /// Reads the manifest beside `output`; `Ok(None)` if there is none.
    ///
    /// # Errors
    /// [`StudyError::Io`] for a manifest that exists but cannot be read or parsed.
    pub fn read_beside(output: &Path) -> Result<Option<Manifest>, StudyError> {
        let path = manifest_path(output);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&path, e)),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| StudyError::Io { path: path.display().to_string(), message: format!("not a manifest: {e}") })
    }
}

/// `FILE.manifest.json` for the output `FILE`.
pub fn manifest_path(output: &Path) -> PathBuf {
    let mut name = output.as_os_str().to_owned();
    name.push(".manifest.json");
    PathBuf::from(name)
}

/// A stable hash of `scenario` in canonical form: the 64-bit FNV-1a hash of its JSON
/// serialisation (fields in declaration order, numbers in shortest round-trip form), as
/// `fnv1a64:` and 16 hex digits. A scenario read from TOML or JSON, with any whitespace or
/// comments, hashes the same as long as it parses to the same values.
pub fn scenario_hash(scenario: &Scenario) -> String {
    let canonical = serde_json::to_string(scenario).unwrap_or_default();
    format!("fnv1a64:{:016x}", fnv1a64(canonical.as_bytes()))
}

/// FNV-1a, 64 bits (Fowler, Noll, Vo): a fixed, documented hash, unlike std's randomised
/// `DefaultHasher`.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

fn io(path: &Path, e: std::io::Error) -> StudyError {
    StudyError::Io { path: path.display().to_string(), message: e.to_string() }
}

/// What to do with a shard's output file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resume {
    /// It is complete for this very shard and study: nothing to do.
    Complete,
    /// Compute it from scratch (absent, partial, of another study, or `force`d); any
    /// manifest beside it has been removed, so a run killed while writing leaves none.
    Redo,
}

/// Whether `output` already holds the complete rows of `expected` (its manifest equals
/// `expected` and the file has the header and `expected.rows` complete lines), unless
/// `force`. Before a redo the old manifest is deleted: the new one is written only after
/// the new rows ([`write_manifest`]).
///
/// # Errors
/// [`StudyError::Io`] if an old manifest cannot be read or removed.
pub fn resume(output: &Path, expected: &Manifest, force: bool) -> Result<Resume, StudyError> {
    if !force && Manifest::read_beside(output).ok().flatten().as_ref() == Some(expected) {
        if let Ok(lines) = complete_lines(output) {
            if lines == expected.rows + 1 {
                return Ok(Resume::Complete);
            }
        }
    }
    let path = manifest_path(output);
    match std::fs::remove_file(&path) {
        Ok(()) => Ok(Resume::Redo),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Resume::Redo),
        Err(e) => Err(io(&path, e)),
    }
}

/// Writes `manifest` beside `output`: call it after the rows are flushed.
///
/// # Errors
/// [`StudyError::Io`] if the file cannot be written.
pub fn write_manifest(output: &Path, manifest: &Manifest) -> Result<(), StudyError> {
    let path = manifest_path(output);
    let text = serde_json::to_string_pretty(manifest).unwrap_or_default() + "\n";
    std::fs::write(&path, text).map_err(|e| io(&path, e))
}

/// Number of lines of `path`.
///
/// # Errors
/// A message if it cannot be read or its last line is not terminated.
fn complete_lines(path: &Path) -> Result<usize, String> {
    let mut bytes = Vec::new();
    File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(|e| e.to_string())?;
    if bytes.last().is_some_and(|&b| b != b'\n') {
        return Err("its last line is cut off (no newline at the end)".into());
    }
    Ok(bytes.iter().filter(|&&b| b == b'\n').count())
}

/// Merges shard outputs into `out`: checks that their manifests describe one study (same
/// flexarm version, subcommand, options, scenario hash and `N`), that every shard
/// `0..N` is given exactly once, and that every file has the same header and exactly its
/// manifest's number of complete rows; then writes the header and the rows in global item
/// order — the bytes an unsharded run writes. `on_row` sees each data row (without its
/// newline) in that order. Returns the common manifest with shard `0/1`.
///
/// # Errors
/// [`StudyError::Merge`] naming the file and the reason for anything that is not one
/// complete study; [`StudyError::Io`] for a file that cannot be read or written.
pub fn merge(
    shard_files: &[PathBuf],
    out: &mut dyn Write,
    mut on_row: impl FnMut(&str) -> Result<(), StudyError>,
) -> Result<Manifest, StudyError> {
    let refuse = |m: String| StudyError::Merge(m);
    if shard_files.is_empty() {
        return Err(refuse("no shard files given".into()));
    }
    let mut shards: Vec<(PathBuf, Manifest)> = Vec::with_capacity(shard_files.len());
    for path in shard_files {
        let manifest = Manifest::read_beside(path)?.ok_or_else(|| {
            refuse(format!(
                "{}: no manifest {} (the shard is incomplete or still running)",
                path.display(),
                manifest_path(path).display()
            ))
        })?;
        shards.push((path.clone(), manifest));
    }
    let (first_path, first) = &shards[0];
    for (path, m) in &shards[1..] {
        let differ = |what: &str, a: &dyn std::fmt::Display, b: &dyn std::fmt::Display| {
            refuse(format!(
                "{} and {} are from different studies: {what} {a} vs {b}",
                first_path.display(),
                path.display()
            ))
        };
        if m.flexarm_version != first.flexarm_version {
            return Err(differ("flexarm version", &first.flexarm_version, &m.flexarm_version));
        }
        if m.study.subcommand() != first.study.subcommand() {
            return Err(differ("subcommand", &first.study.subcommand(), &m.study.subcommand()));
        }
        if m.scenario_hash != first.scenario_hash {
            return Err(differ("scenario (hash)", &first.scenario_hash, &m.scenario_hash));
        }
        let (a, b) = (first.study.options(), m.study.options());
        if let Some((name, value)) = a.iter().find(|(k, v)| b.get(*k) != Some(v)) {
            return Err(differ(&format!("--{name}"), value, &b.get(name).cloned().unwrap_or_default()));
        }
        if m.shard.count() != first.shard.count() {
            return Err(differ("shard count N", &first.shard.count(), &m.shard.count()));
        }
        if m.items != first.items {
            return Err(differ("item count", &first.items, &m.items));
        }
    }
    let n = first.shard.count();
    let mut by_index: Vec<Option<&PathBuf>> = vec![None; n];
    for (path, m) in &shards {
        let slot = &mut by_index[m.shard.index()];
        if let Some(previous) = slot {
            return Err(refuse(format!(
                "shard {} is given twice: {} and {}",
                m.shard,
                previous.display(),
                path.display()
            )));
        }
        *slot = Some(path);
    }
    let missing: Vec<String> =
        by_index.iter().enumerate().filter(|(_, p)| p.is_none()).map(|(k, _)| format!("{k}/{n}")).collect();
    if !missing.is_empty() {
        return Err(refuse(format!("shard {} missing (every shard 0..{n} must be given once)", missing.join(", "))));
    }
    let mut header: Option<String> = None;
    let mut readers = Vec::with_capacity(n);
    for (path, m) in &shards {
        let lines = complete_lines(path).map_err(|e| refuse(format!("{}: {e}", path.display())))?;
        let expected = m.shard.len(m.items) + 1;
        if m.rows + 1 != expected || lines != expected {
            return Err(refuse(format!(
                "{}: has {} rows, its manifest says shard {} of {} items holds {} (truncated or overwritten?)",
                path.display(),
                lines.saturating_sub(1),
                m.shard,
                m.items,
                expected - 1
            )));
        }
        let mut reader = BufReader::new(File::open(path).map_err(|e| io(path, e))?);
        let mut first_line = String::new();
        reader.read_line(&mut first_line).map_err(|e| io(path, e))?;
        match &header {
            None => header = Some(first_line),
            Some(h) if *h != first_line => {
                return Err(refuse(format!("{}: its header differs from {}'s", path.display(), first_path.display())));
            }
            Some(_) => {}
        }
        readers.push((m.shard.index(), path, reader));
    }
    readers.sort_by_key(|r| r.0);
    out.write_all(header.unwrap_or_default().as_bytes()).map_err(|e| refuse(format!("cannot write: {e}")))?;
    let mut line = String::new();
    for item in 0..first.items {
        let (_, path, reader) = &mut readers[item % n];
        line.clear();
        reader.read_line(&mut line).map_err(|e| io(path, e))?;
        out.write_all(line.as_bytes()).map_err(|e| refuse(format!("cannot write: {e}")))?;
        on_row(line.trim_end_matches('\n'))?;
    }
    out.flush().map_err(|e| refuse(format!("cannot write: {e}")))?;
    Ok(Manifest { shard: Shard::ALL, rows: first.items, ..first.clone() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_the_published_test_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn the_scenario_hash_ignores_format_whitespace_and_comments() {
        use crate::scenario::Format;
        let s = Scenario::built_in("fig5-bench").unwrap();
        let toml = s.to_toml();
        let commented = format!("# a comment\n\n{}", toml.replace(" = ", "   =   "));
        let a = Scenario::parse(&commented, Format::Toml).unwrap();
        let b = Scenario::parse(&s.to_json(), Format::Json).unwrap();
        assert_eq!(scenario_hash(&a), scenario_hash(&s));
        assert_eq!(scenario_hash(&b), scenario_hash(&s));
        let mut c = s.clone();
        c.t_end = 9.0;
        assert_ne!(scenario_hash(&c), scenario_hash(&s));
    }
}
