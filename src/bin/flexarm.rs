//! `flexarm`: run scenarios, check gains and write CSVs without writing Rust.
//!
//! Exit status: 0 on success, 2 for bad input (one line on stderr naming the file, the key
//! and, for TOML, the line), 3 when a run diverges (the CSV up to that time is written).

use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{CommandFactory, Parser, Subcommand};
use flexarm::report::CertifyReport;
use flexarm::scenario::{Format, Scenario};
use flexarm::stability::{Certifier, GainMap};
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
    },
    /// List the built-in scenarios.
    Scenarios,
    /// Print a built-in scenario as TOML: a template to edit.
    Scenario {
        /// The built-in's name.
        name: String,
    },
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

/// Gain values parsed from `MIN:MAX:STEPS`.
#[derive(Debug, Clone)]
struct GainGrid(Vec<f64>);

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
    let (certifier, prepared) = certifier(&loaded)?;
    let failed = |e: Error| bad(format!("{}: {e}", loaded.origin));
    let loop_certifier = prepared.loop_certifier().map_err(failed)?;
    let looped = loop_certifier.certify().map_err(failed)?;
    let checks = loop_certifier.idealised().map_err(failed)?;
    if json {
        println!("{}", CertifyReport::new(&certifier, &checks).with_loop(&looped).to_json());
        return Ok(());
    }
    let [printed, corrected, tight] = checks;
    let bound = certifier.bound();
    let class = match bound.class() {
        flexarm::model::UncertaintyClass::Both => "both",
        flexarm::model::UncertaintyClass::Sum => "sum",
        flexarm::model::UncertaintyClass::ComponentBoth => "component-both",
        flexarm::model::UncertaintyClass::ComponentSum => "component-sum",
    };
    println!(
        "{}: k1 = {}, k2 = {}, uncertainty class {class}, eta1 = {}, eta2 = {}",
        loaded.origin,
        certifier.k1(),
        certifier.k2(),
        bound.eta1(),
        bound.eta2()
    );
    print_loop(&looped);
    match printed.paper.filter(|_| printed.certified) {
        Some(p) => println!(
            "  printed (16)-(18): hold with alpha = {:.6}, beta = {:.6}, gamma = {:.6} -- not a guarantee: as printed they hold for any gains (see flexarm::stability)",
            p.alpha, p.beta, p.gamma
        ),
        None => println!("  printed (16)-(18): no (alpha, beta, gamma) satisfies them"),
    }
    println!("    {}", scope_line(&printed, "margin"));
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
        let lower = name == "corrected" && c.margin.is_finite();
        println!("    {}", scope_line(c, if lower { "margin >=" } else { "margin" }));
    }
    Ok(())
}

/// A margin as printed: a number or "unbounded".
fn margin_text(m: f64) -> String {
    if m == f64::INFINITY { "unbounded".into() } else { format!("{m:.6}") }
}

/// The margin of an idealised check and whether it applies to the configured loop.
fn scope_line(c: &flexarm::stability::Certificate, margin: &str) -> String {
    let applies = if c.applies_to_configured_loop {
        "applies to the configured loop".to_owned()
    } else {
        format!("does NOT apply to the configured loop (violated: {})", c.violated.join(", "))
    };
    format!("{margin} {}; idealised check, {applies}", margin_text(c.margin))
}

/// The loop certificate's lines: the verdict first, then the bound and its scope.
fn print_loop(c: &flexarm::stability::LoopCertificate) {
    if !c.certified {
        println!("  loop (as configured): NOT certified: {}", c.reason.as_deref().unwrap_or("no certificate"));
        println!("    margin {}", margin_text(c.margin));
        return;
    }
    let center: Vec<String> = c.center.iter().map(|r| format!("[{:.6}, {:.6}]", r[0], r[1])).collect();
    println!(
        "  loop (as configured): certified, V(t) <= {} exp(-{:.6} t) V(0) + {:.6e} around center [{}]",
        c.gain,
        c.rate,
        c.v_inf,
        center.join(", ")
    );
    let region = c.region.map_or_else(|| "every initial state".to_owned(), |r| format!("V(0) <= {r:.6e}"));
    let applies = if c.applies_to_configured_loop {
        "applies to the configured loop".to_owned()
    } else {
        format!("violated: {}", c.violated.join(", "))
    };
    println!("    {region}; margin {}; {applies}", margin_text(c.margin));
}

fn gain_map(spec: &str, k1: &[f64], k2: &[f64], out: Option<&Path>) -> Result<(), Failure> {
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
        _ => {
            print!("{text}");
            Ok(())
        }
    }
}

/// Creates (truncates) an `--out` file, so an unwritable path is reported before the work.
fn create(path: &Path) -> Result<std::fs::File, Failure> {
    std::fs::File::create(path).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Simulate { scenario, out } => simulate(&scenario, out.as_deref()),
        Command::Certify { scenario, json } => certify(&scenario, json),
        Command::GainMap { scenario, k1, k2, out } => gain_map(&scenario, &k1.0, &k2.0, out.as_deref()),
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
