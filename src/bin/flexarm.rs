//! `flexarm`: run scenarios, check gains and write CSVs without writing Rust.
//!
//! Exit status: 0 on success, 2 for bad input (one line on stderr naming the file, the key
//! and, for TOML, the line), 3 when a run diverges (the CSV up to that time is written).

use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use flexarm::Error;
use flexarm::scenario::{Format, RunError, Scenario, toml_line_of};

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
        let line = match &self.text {
            Some((text, Format::Toml)) => toml_line_of(text, key).map(|l| format!(" (line {l})")),
            _ => None,
        };
        bad(format!("{}: {key}{}: {message}", self.origin, line.unwrap_or_default()))
    }
}

fn simulate(spec: &str, out: Option<&Path>) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let arm = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?.arm;
    let (trajectory, failure) = match loaded.scenario.run() {
        Ok(t) => (t, None),
        Err(RunError::Invalid(e)) => return Err(loaded.invalid(&e.key, &e.message)),
        Err(RunError::Failed(Error::Diverged { source, trajectory })) => {
            let reached = trajectory.times().last().copied().unwrap_or(0.0);
            let message = format!(
                "{}: the run diverged at t = {}: {}; the CSV holds the {} samples up to t = {reached}",
                loaded.origin,
                source.t,
                source.kind,
                trajectory.len()
            );
            (*trajectory, Some(Failure { status: 3, message }))
        }
        Err(RunError::Failed(other)) => return Err(bad(format!("{}: {other}", loaded.origin))),
    };
    let written = match out {
        Some(path) => std::fs::File::create(path)
            .and_then(|f| flexarm::csv::write(&arm, &trajectory, std::io::BufWriter::new(f)))
            .map_err(|e| format!("{}: cannot write: {e}", path.display())),
        None => flexarm::csv::write(&arm, &trajectory, std::io::stdout().lock()).map_err(|e| format!("<stdout>: {e}")),
    };
    written.map_err(bad)?;
    failure.map_or(Ok(()), Err)
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Simulate { scenario, out } => simulate(&scenario, out.as_deref()),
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
    let cli = Cli::parse();
    let _ = std::io::stderr().is_terminal();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure { status, message }) => {
            eprintln!("flexarm: error: {message}");
            ExitCode::from(status)
        }
    }
}
