//! `flexarm`: run scenarios, check gains and write CSVs without writing Rust.
//!
//! Exit status: 0 on success, 2 for bad input (one line on stderr naming the file, the key
//! and, for TOML, the line; a bad `--shard`; shards that do not merge into one study), 3 when
//! a `simulate` run diverges (the CSV up to that time is written). A diverging run inside
//! `montecarlo` is a row with `diverged = true`.

use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{CommandFactory, Parser, Subcommand};
use flexarm::montecarlo::{MonteCarlo, Row, Summary};
use flexarm::report::CertifyReport;
use flexarm::scenario::{Format, Scenario};
use flexarm::stability::{Certifier, GainMap};
use flexarm::study::{self, Manifest, Resume, Shard, StudyError, StudyKind};
use flexarm::{Error, Outcome};

#[derive(Parser)]
#[command(name = "flexarm", version, about = "Simulate and certify continuum arms (Ivanescu et al.)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario and write its trajectory as CSV.
    Simulate {
        /// A built-in name (see `scenarios`), a .toml/.json file, or - for standard input.
        scenario: String,
        /// Write the CSV here instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Check the scenario's gains against its uncertainty bound: the paper's printed
    /// conditions (16)-(18), the corrected conditions and the tight certificate.
    Certify {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run the three checks over a grid of gains.
    GainMap {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// k1 grid as MIN:MAX:STEPS (STEPS values, ends included).
        #[arg(long, value_parser = parse_grid)]
        k1: GainGrid,
        /// k2 grid as MIN:MAX:STEPS.
        #[arg(long, value_parser = parse_grid)]
        k2: GainGrid,
        /// Write here (.json for JSON, anything else CSV) instead of CSV on standard output.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        sharding: Sharding,
    },
    /// Run a Monte Carlo study: the scenario with every plant parameter and both gains
    /// perturbed, one CSV row per run, then a summary (quantiles, failures).
    Montecarlo {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// Number of runs (work items 0..RUNS).
        #[arg(long)]
        runs: usize,
        /// Master seed: run i draws from a stream seeded by (SEED, i) alone.
        #[arg(long)]
        seed: u64,
        /// Relative spread of every factor, in [0, 1).
        #[arg(long, default_value_t = 0.2)]
        spread: f64,
        /// Write the CSV here instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write the summary here as JSON instead of as text on standard error.
        #[arg(long)]
        summary: Option<PathBuf>,
        #[command(flatten)]
        sharding: Sharding,
    },
    /// Merge shard outputs into the bytes an unsharded run writes, after checking their
    /// manifests; for Monte Carlo, then the summary.
    Merge {
        /// The merged CSV.
        out: PathBuf,
        /// Every shard's CSV (its manifest beside it), in any order.
        #[arg(required = true)]
        shard_files: Vec<PathBuf>,
        /// Write the Monte Carlo summary here as JSON instead of as text on standard error.
        #[arg(long)]
        summary: Option<PathBuf>,
    },
    /// List the built-in scenarios.
    Scenarios,
    /// Print a built-in scenario as TOML: a template to edit.
    Scenario {
        /// The built-in's name.
        name: String,
    },
}

/// How a study is split and run: the options `montecarlo` and `gain-map` share.
#[derive(clap::Args)]
struct Sharding {
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<std::num::NonZeroUsize>,
    /// Run only the work items i with i mod N = K (K/N, 0 <= K < N), or take K and N from
    /// the array job's variables (auto: Slurm, AWS Batch, Kubernetes). Needs --out; the
    /// manifest is written beside it.
    #[arg(long, allow_hyphen_values = true)]
    shard: Option<String>,
    /// Redo a shard whose output is already complete.
    #[arg(long)]
    force: bool,
}

impl Sharding {
    /// The shard to run and where its manifest goes: `None` for an unsharded run.
    fn resolve<'a>(&self, out: Option<&'a Path>) -> Result<Option<(Shard, &'a Path)>, Failure> {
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

    /// `Ok(true)` when the shard's output is complete and nothing is to be done.
    fn already_done(&self, sharded: Option<(Shard, &Path)>, manifest: Option<&Manifest>) -> Result<bool, Failure> {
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

fn study_failure(e: StudyError) -> Failure {
    bad(e.to_string())
}

/// A progress bar on standard error for `len` work items, if it is a terminal.
fn progress_bar(len: usize) -> Option<indicatif::ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(len as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {per_sec} eta {eta}") {
            bar.set_style(style);
        }
        bar
    })
}

/// The CSV sink of a study: `--out FILE` (created now, so an unwritable path fails before
/// the work) or standard output.
fn csv_sink(out: Option<&Path>) -> Result<(Box<dyn Write>, String), Failure> {
    Ok(match out {
        Some(path) => (Box::new(std::io::BufWriter::new(create(path)?)), path.display().to_string()),
        None => (Box::new(std::io::BufWriter::new(std::io::stdout().lock())), "<stdout>".to_owned()),
    })
}

/// The Monte Carlo summary: JSON to `--summary FILE`, or text on standard error.
fn write_summary(summary: &Summary, file: Option<&Path>) -> Result<(), Failure> {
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

struct MonteCarloArgs {
    scenario: String,
    runs: usize,
    seed: u64,
    spread: f64,
    out: Option<PathBuf>,
    summary: Option<PathBuf>,
    sharding: Sharding,
}

fn montecarlo(a: MonteCarloArgs) -> Result<(), Failure> {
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
    let (mut sink, name) = csv_sink(a.out.as_deref())?;
    let bar = progress_bar(shard.len(a.runs));
    let tick = || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    };
    let summary =
        study.write_csv(shard, a.sharding.threads.map(usize::from), &mut sink, &name, tick).map_err(study_failure)?;
    drop(sink);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let (Some((_, out)), Some(m)) = (sharded, &manifest) {
        study::write_manifest(out, m).map_err(study_failure)?;
    }
    write_summary(&summary, a.summary.as_deref())
}

fn merge(out: &Path, files: &[PathBuf], summary_file: Option<&Path>) -> Result<(), Failure> {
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

/// Why the tool stops: the exit status and the one line for stderr.
struct Failure {
    status: u8,
    message: String,
}

fn bad(message: impl Into<String>) -> Failure {
    Failure { status: 2, message: message.into() }
}

/// A scenario and where it came from (for messages), with its text when read from one.
struct Loaded {
    scenario: Scenario,
    origin: String,
    text: Option<(String, Format)>,
}

fn load(spec: &str) -> Result<Loaded, Failure> {
    if let Some(scenario) = Scenario::built_in(spec) {
        return Ok(Loaded { scenario, origin: format!("built-in `{spec}`"), text: None });
    }
    let (origin, text, path) = if spec == "-" {
        let mut text = String::new();
        std::io::stdin().read_to_string(&mut text).map_err(|e| bad(format!("<stdin>: cannot read: {e}")))?;
        ("<stdin>".to_owned(), text, None)
    } else {
        let path = Path::new(spec);
        if !path.exists() && !spec.contains(['.', '/', '\\']) {
            return Err(bad(format!(
                "{spec}: no such built-in scenario or file (built-ins: {})",
                Scenario::BUILT_IN.join(", ")
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("{spec}: cannot read: {e}")))?;
        (spec.to_owned(), text, Some(path))
    };
    let format = Format::detect(path, &text);
    let scenario = Scenario::parse(&text, format).map_err(|e| bad(format!("{origin}: {e}")))?;
    Ok(Loaded { scenario, origin, text: Some((text, format)) })
}

impl Loaded {
    /// `origin: key (line N): message` for a validation error.
    fn invalid(&self, key: &str, message: &str) -> Failure {
        let line = self.text.as_ref().and_then(|(text, format)| format.line_of(text, key));
        let line = line.map(|l| format!(" (line {l})"));
        bad(format!("{}: {key}{}: {message}", self.origin, line.unwrap_or_default()))
    }
}

fn simulate(spec: &str, out: Option<&Path>) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let arm = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?.arm;
    // Opened before the run (after validation, so a bad scenario leaves the file alone):
    // an unwritable path fails now, not after the whole integration.
    let file = out.map(create).transpose()?;
    let run = loaded.scenario.run().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let trajectory = run.trajectory;
    let failure = match run.outcome {
        Outcome::Completed => None,
        Outcome::Diverged(source) => {
            let reached = trajectory.times().last().copied().unwrap_or(0.0);
            let message = format!(
                "{}: the run diverged at t = {}: {}; the CSV holds the {} samples up to t = {reached}",
                loaded.origin,
                source.t,
                source.kind,
                trajectory.len()
            );
            Some(Failure { status: 3, message })
        }
        // No observer of this run stops it.
        Outcome::Interrupted { t } => {
            Some(Failure { status: 3, message: format!("{}: the run was interrupted at t = {t}", loaded.origin) })
        }
    };
    let written = match (out, file) {
        (Some(path), Some(f)) => flexarm::csv::write(&arm, &trajectory, std::io::BufWriter::new(f))
            .map_err(|e| format!("{}: cannot write: {e}", path.display())),
        _ => flexarm::csv::write(&arm, &trajectory, std::io::stdout().lock()).map_err(|e| format!("<stdout>: {e}")),
    };
    written.map_err(bad)?;
    failure.map_or(Ok(()), Err)
}

/// Most values on one axis of a gain grid.
const MAX_GRID_STEPS: usize = 10_000;

/// Gain values parsed from `MIN:MAX:STEPS`, with the text (recorded in shard manifests).
#[derive(Debug, Clone)]
struct GainGrid {
    spec: String,
    values: Vec<f64>,
}

/// `MIN:MAX:STEPS` → `STEPS` evenly spaced values from `MIN` to `MAX`.
fn parse_grid(text: &str) -> Result<GainGrid, String> {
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
    Ok(GainGrid { spec: text.to_owned(), values: (0..n).map(|i| grid_point(lo, hi, i, n)).collect() })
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

/// The certifier of a scenario: its arm, gains and uncertainty bound.
fn certifier(loaded: &Loaded) -> Result<(Certifier, flexarm::scenario::Prepared), Failure> {
    let prepared = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let c = &loaded.scenario.controller;
    let certifier = Certifier::with_bound(&prepared.arm, c.k1, c.k2, prepared.uncertainty)
        .map_err(|e| bad(format!("{}: {e}", loaded.origin)))?;
    Ok((certifier, prepared))
}

fn certify(spec: &str, json: bool) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let (certifier, _) = certifier(&loaded)?;
    let checks = certifier.all().map_err(|e| bad(format!("{}: {e}", loaded.origin)))?;
    if json {
        println!("{}", CertifyReport::new(&certifier, &checks).to_json());
        return Ok(());
    }
    let [printed, corrected, tight] = checks;
    let bound = certifier.bound();
    let class = match bound.class() {
        flexarm::model::UncertaintyClass::Both => "both",
        flexarm::model::UncertaintyClass::Sum => "sum",
    };
    println!(
        "{}: k1 = {}, k2 = {}, uncertainty class {class}, eta1 = {}, eta2 = {}",
        loaded.origin,
        certifier.k1(),
        certifier.k2(),
        bound.eta1(),
        bound.eta2()
    );
    match printed.paper.filter(|_| printed.certified) {
        Some(p) => println!(
            "  printed (16)-(18): hold with alpha = {:.6}, beta = {:.6}, gamma = {:.6} -- not a guarantee: as printed they hold for any gains (see flexarm::stability)",
            p.alpha, p.beta, p.gamma
        ),
        None => println!("  printed (16)-(18): no (alpha, beta, gamma) satisfies them"),
    }
    for (name, c) in [("corrected", &corrected), ("tight", &tight)] {
        if c.is_guarantee() {
            let p = c.normalized_lyapunov().first().copied().unwrap_or_default();
            println!(
                "  {name}: certified, V(t) <= V(0) exp(-{:.6} t) ({:.6} /s on |x|), P/lambda_max = [[{:.6}, {:.6}], [{:.6}, {:.6}]]",
                c.rate,
                c.state_rate(),
                p[0][0],
                p[0][1],
                p[1][0],
                p[1][1]
            );
        } else {
            println!(
                "  {name}: not certified ({})",
                c.failure.as_ref().map_or_else(|| "no certificate".into(), |f| format!("{f:?}"))
            );
        }
    }
    Ok(())
}

fn gain_map(spec: &str, k1: &GainGrid, k2: &GainGrid, out: Option<&Path>, sharding: &Sharding) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let (certifier, prepared) = certifier(&loaded)?;
    let bound = certifier.bound();
    let as_json = out.is_some_and(|p| p.extension().is_some_and(|e| e == "json"));
    if !as_json {
        return gain_map_csv(&loaded, &prepared.arm, bound, k1, k2, out, sharding);
    }
    if sharding.shard.is_some() || sharding.force {
        return Err(bad("`--shard` writes CSV rows to merge: use an --out that does not end in .json"));
    }
    let (k1, k2) = (&k1.values[..], &k2.values[..]);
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
    let text = serde_json::to_string_pretty(&map).unwrap_or_default();
    match (out, sink.as_mut()) {
        (Some(path), Some(file)) => {
            file.write_all(text.as_bytes()).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
        }
        _ => {
            print!("{text}");
            Ok(())
        }
    }
}

/// The gain map as CSV rows in global grid order (point `i·n2 + j` is `(k1[i], k2[j])`), on
/// all cores, sharded on request.
fn gain_map_csv(
    loaded: &Loaded,
    arm: &flexarm::model::Arm,
    bound: flexarm::model::UncertaintyBound,
    k1: &GainGrid,
    k2: &GainGrid,
    out: Option<&Path>,
    sharding: &Sharding,
) -> Result<(), Failure> {
    let sharded = sharding.resolve(out)?;
    let shard = sharded.map_or(Shard::ALL, |s| s.0);
    let items = k1.values.len() * k2.values.len();
    let kind = StudyKind::GainMap { k1: k1.spec.clone(), k2: k2.spec.clone() };
    let manifest = sharded.map(|(shard, _)| Manifest::new(kind, &loaded.scenario, shard, items));
    if sharding.already_done(sharded, manifest.as_ref())? {
        return Ok(());
    }
    let (mut sink, name) = csv_sink(out)?;
    let bar = progress_bar(shard.len(items));
    let tick = || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    };
    let n2 = k2.values.len();
    GainMap::write_csv(
        arm,
        bound,
        &k1.values,
        &k2.values,
        shard,
        sharding.threads.map(usize::from),
        &mut sink,
        &name,
        tick,
    )
    .map_err(|e| match e {
        // `parse_grid` admits only finite gains >= 0, so a point's error is about the scenario.
        StudyError::Item { index, message } => bad(format!(
            "{}: at k1 = {}, k2 = {}: {message}",
            loaded.origin,
            k1.values[index / n2],
            k2.values[index % n2]
        )),
        other => study_failure(other),
    })?;
    drop(sink);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let (Some((_, out)), Some(m)) = (sharded, &manifest) {
        study::write_manifest(out, m).map_err(study_failure)?;
    }
    Ok(())
}

/// Creates (truncates) an `--out` file, so an unwritable path is reported before the work.
fn create(path: &Path) -> Result<std::fs::File, Failure> {
    std::fs::File::create(path).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Simulate { scenario, out } => simulate(&scenario, out.as_deref()),
        Command::Certify { scenario, json } => certify(&scenario, json),
        Command::GainMap { scenario, k1, k2, out, sharding } => {
            gain_map(&scenario, &k1, &k2, out.as_deref(), &sharding)
        }
        Command::Montecarlo { scenario, runs, seed, spread, out, summary, sharding } => {
            montecarlo(MonteCarloArgs { scenario, runs, seed, spread, out, summary, sharding })
        }
        Command::Merge { out, shard_files, summary } => merge(&out, &shard_files, summary.as_deref()),
        Command::Scenarios => {
            let mut stdout = std::io::stdout().lock();
            for name in Scenario::BUILT_IN {
                let _ = writeln!(stdout, "{name}");
            }
            Ok(())
        }
        Command::Scenario { name } => match Scenario::built_in(&name) {
            Some(s) => {
                print!("{}", s.to_toml());
                Ok(())
            }
            None => {
                Err(bad(format!("{name}: no such built-in scenario (built-ins: {})", Scenario::BUILT_IN.join(", "))))
            }
        },
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print as usual and exit 0.
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => e.exit(),
        Err(e) => {
            // clap's message spans several lines (usage, tips); the contract is one line:
            // its first paragraph, joined ("... not provided:\n  <SCENARIO>" included).
            let first = if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                let names: Vec<String> = Cli::command().get_subcommands().map(|c| c.get_name().to_owned()).collect();
                format!("a subcommand is required: {}", names.join(", "))
            } else {
                let rendered = e.render().to_string();
                let paragraph: Vec<&str> = rendered
                    .lines()
                    .map(str::trim)
                    .skip_while(|l| l.is_empty())
                    .take_while(|l| !l.is_empty())
                    .collect();
                let first = paragraph.join(" ");
                first.strip_prefix("error:").map_or(first.as_str(), str::trim).to_owned()
            };
            eprintln!("flexarm: error: {first} (see `flexarm --help`)");
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure { status, message }) => {
            eprintln!("flexarm: error: {message}");
            ExitCode::from(status)
        }
    }
}
