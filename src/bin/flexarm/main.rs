//! `flexarm`: run scenarios, check gains and write CSVs without writing Rust.
//!
//! Exit status: 0 on success (also when standard output is closed early, as by `| head`),
//! 2 for bad input (one line on stderr naming the file, the key and, for TOML, the line; a
//! bad `--shard`; shards that do not merge into one study), 3 when a `simulate` run diverges
//! (the CSV up to that time is written). A diverging run inside `montecarlo` is a row with
//! `diverged = true`.

mod certify;
mod design;
mod gain_map;
mod identify;
mod merge;
mod montecarlo;
mod sharding;
mod simulate;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{CommandFactory, Parser, Subcommand};
use flexarm::scenario::{Format, Scenario, Source, SourceError};

use crate::gain_map::{GainGrid, parse_grid};
use crate::montecarlo::MonteCarloArgs;
use crate::sharding::Sharding;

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
        /// Do not print the summary of the run on standard error.
        #[arg(long)]
        quiet: bool,
        /// Print the integrator's steps, right-hand-side evaluations and the wall time on
        /// standard error.
        #[arg(long)]
        stats: bool,
        /// Write the curvature, torque, backbone and tip-path figures (SVG and PNG) into
        /// this folder (created if missing).
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
        /// Write the backbone points at every output time as CSV (`t,s,x,y,z`) to this file.
        #[arg(long, value_name = "FILE")]
        backbone: Option<PathBuf>,
    },
    /// Check the scenario's gains against its uncertainty bound: the paper's printed
    /// conditions (16)-(18), the corrected conditions and the tight certificate.
    Certify {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Ask whether the parameter box certifies this V-rate, 1/s, as `design --rate`
        /// does: the robust search refines until every cell certifies it or finds a plant
        /// below it (without it, the search stops at its 2 % tolerance, so it may report a
        /// rate just below one `design` proved).
        #[arg(long)]
        rate: Option<f64>,
    },
    /// Find the smallest k1 (within 2 %) and, at it, the k2 of largest rate that certify a
    /// V-rate over the scenario's parameter box (the [uncertainty] intervals).
    Design {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// The V-rate to certify, 1/s.
        #[arg(long)]
        rate: f64,
        /// Largest k1 allowed.
        #[arg(long, default_value_t = 200.0)]
        k1_max: f64,
        /// Largest k2 allowed.
        #[arg(long, default_value_t = 100.0)]
        k2_max: f64,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Write the scenario with the designed gains here (.json for JSON, else TOML).
        #[arg(long)]
        out: Option<PathBuf>,
        /// One (k1, k2) per component of every segment (theta != q allowed).
        #[arg(long)]
        per_component: bool,
    },
    /// Run the three idealised checks and the configured loop's certificate over a grid of
    /// gains.
    GainMap {
        /// A built-in name, a .toml/.json file, or - for standard input.
        scenario: String,
        /// k1 grid as MIN:MAX:STEPS (STEPS values, ends included). A negative MIN is read
        /// as the grid it is (and refused by name), not as another flag.
        #[arg(long, value_parser = parse_grid, allow_hyphen_values = true)]
        k1: GainGrid,
        /// k2 grid as MIN:MAX:STEPS.
        #[arg(long, value_parser = parse_grid, allow_hyphen_values = true)]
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
    /// Fit the per-segment coefficients of eq. (2) to a logged run, with a simultaneous
    /// confidence box and the residual's uncertainty bound.
    Identify {
        /// The run's CSV (t, then kappa_*, dkappa_*, tau_* per segment; other columns ignored).
        run: PathBuf,
        /// Number of segments in the run.
        #[arg(long)]
        segments: usize,
        /// Segment length l in m: one value for all segments, or comma-separated per segment.
        #[arg(long)]
        length: Option<String>,
        /// Inertia density I_p: one value, or comma-separated per segment.
        #[arg(long)]
        inertia: Option<String>,
        /// Confidence level of the simultaneous box.
        #[arg(long, default_value_t = 0.95)]
        confidence: f64,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Write a scenario with [plant] = the estimates and [uncertainty] = the box and eta.
        #[arg(long, value_name = "SCENARIO")]
        out: Option<PathBuf>,
        /// The scenario whose other tables --out keeps (default: built-in fig5 with N segments).
        #[arg(long, value_name = "SCENARIO")]
        template: Option<String>,
    },
    /// List the built-in scenarios, one line each.
    Scenarios,
    /// Print a built-in scenario as TOML: a template to edit.
    Scenario {
        /// The built-in's name.
        name: String,
    },
}

/// Why the tool stops: the exit status and the one line for stderr.
pub(crate) struct Failure {
    status: u8,
    message: String,
}

pub(crate) fn bad(message: impl Into<String>) -> Failure {
    Failure { status: 2, message: message.into() }
}

/// A scenario and where it came from, as every subcommand reads it.
pub(crate) type Loaded = Source;

/// A built-in name, a file, or `-` for a scenario text on stdin.
pub(crate) fn load(spec: &str) -> Result<Loaded, Failure> {
    if spec != "-" {
        return Ok(Source::built_in_or_file(spec)?);
    }
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).map_err(|e| bad(format!("<stdin>: cannot read: {e}")))?;
    let format = Format::detect(None, &text);
    Ok(Source::text(text, format, "<stdin>")?)
}

impl From<SourceError> for Failure {
    fn from(e: SourceError) -> Failure {
        bad(e.to_string())
    }
}

/// Creates (truncates) an `--out` file, so an unwritable path is reported before the work.
pub(crate) fn create(path: &Path) -> Result<std::fs::File, Failure> {
    std::fs::File::create(path).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
}

/// Writes to standard output through `write`. A closed standard output (the reader of a
/// pipe has gone, as `head` does) ends the output quietly: it is not an error.
pub(crate) fn to_stdout(write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), Failure> {
    let mut out = std::io::stdout().lock();
    match write(&mut out).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(bad(format!("<stdout>: {e}"))),
        _ => Ok(()),
    }
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Simulate { scenario, out, quiet, stats, plots, backbone } => {
            let outputs = simulate::Outputs { csv: out, summary: !quiet, stats, plots, backbone };
            simulate::simulate(&scenario, &outputs)
        }
        Command::Certify { scenario, json, rate } => certify::certify(&scenario, json, rate),
        Command::Design { scenario, rate, k1_max, k2_max, json, out, per_component } => {
            let request = design::Request { rate, k1_max, k2_max, json, out: out.as_deref(), per_component };
            design::design(&scenario, &request)
        }
        Command::GainMap { scenario, k1, k2, out, sharding } => {
            gain_map::gain_map(&scenario, &k1, &k2, out.as_deref(), &sharding)
        }
        Command::Montecarlo { scenario, runs, seed, spread, out, summary, sharding } => {
            montecarlo::montecarlo(MonteCarloArgs { scenario, runs, seed, spread, out, summary, sharding })
        }
        Command::Merge { out, shard_files, summary } => merge::merge(&out, &shard_files, summary.as_deref()),
        Command::Identify { run, segments, length, inertia, confidence, json, out, template } => {
            let request = identify::Request {
                run,
                segments,
                length: identify::parse_list("--length", length.as_deref())?,
                inertia: identify::parse_list("--inertia", inertia.as_deref())?,
                confidence,
                json,
                out,
                template,
            };
            identify::identify(&request)
        }
        Command::Scenarios => to_stdout(|out| {
            for name in Scenario::BUILT_IN {
                writeln!(out, "{name:<13} {}", Scenario::describe_built_in(name).unwrap_or_default())?;
            }
            Ok(())
        }),
        Command::Scenario { name } => match Scenario::built_in(&name) {
            Some(s) => to_stdout(|out| out.write_all(s.to_toml().as_bytes())),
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
