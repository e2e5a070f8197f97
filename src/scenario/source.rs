//! Where a scenario comes from: a built-in name, a file, or a text, and the one-line
//! messages that name the origin, the key and (for TOML) the line. The command-line tool and
//! the Python bindings read scenarios through this one place, so that they accept the same
//! inputs and print the same lines.

use std::path::Path;

use super::build::ScenarioError;
use super::files::{Format, ParseError};
use super::schema::Scenario;

/// A scenario together with its origin (`built-in `fig5``, a path, `<stdin>`, …) and, when
/// it was read from a text, that text, so that a validation error can name its line.
#[derive(Debug, Clone)]
pub struct Source {
    /// The parsed scenario.
    pub scenario: Scenario,
    /// Where it came from, as messages name it.
    pub origin: String,
    text: Option<(String, Format)>,
}

/// Why a scenario could not be read. Its `Display` is the one line the CLI prints after
/// `flexarm: error: ` and the Python bindings raise as `ValueError`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// Neither a built-in name nor an existing file.
    #[error("{spec}: no such built-in scenario or file (built-ins: {})", Scenario::BUILT_IN.join(", "))]
    Unknown {
        /// What was asked for.
        spec: String,
    },
    /// The file exists (or was named) but cannot be read.
    #[error("{origin}: cannot read: {message}")]
    Unreadable {
        /// The path.
        origin: String,
        /// The operating system's reason.
        message: String,
    },
    /// The text is not a scenario: a syntax error, an unknown key, a wrong type.
    #[error("{origin}: {error}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// The key, line and message.
        error: ParseError,
    },
    /// The scenario parses but a value is refused ([`Scenario::prepare`]).
    #[error("{origin}: {key}{}: {message}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Invalid {
        /// Where the scenario came from.
        origin: String,
        /// The key of the refused value (`controller.k1`, `segment[1].length`).
        key: String,
        /// Its 1-based line in a TOML text, where known.
        line: Option<usize>,
        /// What the value must satisfy.
        message: String,
    },
}

impl Source {
    /// A built-in scenario by name, else the file at `spec` (TOML or JSON, by extension or
    /// content). A `spec` that is no built-in, names no existing file and looks like a name
    /// (no `.`, `/` or `\`) is reported as an unknown name, listing the built-ins.
    ///
    /// # Errors
    /// [`SourceError::Unknown`], [`SourceError::Unreadable`] or [`SourceError::Parse`].
    pub fn built_in_or_file(spec: &str) -> Result<Source, SourceError> {
        if let Some(scenario) = Scenario::built_in(spec) {
            return Ok(Source { scenario, origin: format!("built-in `{spec}`"), text: None });
        }
        let path = Path::new(spec);
        if !path.exists() && !spec.contains(['.', '/', '\\']) {
            return Err(SourceError::Unknown { spec: spec.to_owned() });
        }
        Source::file(path)
    }

    /// The scenario file at `path`.
    ///
    /// # Errors
    /// [`SourceError::Unreadable`] or [`SourceError::Parse`].
    pub fn file(path: &Path) -> Result<Source, SourceError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SourceError::Unreadable { origin: origin.clone(), message: e.to_string() })?;
        let format = Format::detect(Some(path), &text);
        Source::text(text, format, origin)
    }

    /// A scenario text in `format`, read from `origin` (for messages).
    ///
    /// # Errors
    /// [`SourceError::Parse`].
    pub fn text(text: String, format: Format, origin: impl Into<String>) -> Result<Source, SourceError> {
        let origin = origin.into();
        match Scenario::parse(&text, format) {
            Ok(scenario) => Ok(Source { scenario, origin, text: Some((text, format)) }),
            Err(error) => Err(SourceError::Parse { origin, error }),
        }
    }

    /// A scenario built in memory (a Python dict, say), whose messages name no line: the
    /// caller never saw a text.
    pub fn value(scenario: Scenario, origin: impl Into<String>) -> Source {
        Source { scenario, origin: origin.into(), text: None }
    }

    /// The one-line error for a value of this scenario that `key` names, with its line when
    /// the scenario was read from a TOML text.
    pub fn invalid(&self, key: &str, message: &str) -> SourceError {
        let line = self.text.as_ref().and_then(|(text, format)| format.line_of(text, key));
        SourceError::Invalid { origin: self.origin.clone(), key: key.to_owned(), line, message: message.to_owned() }
    }

    /// [`Source::invalid`] for an error of [`Scenario::prepare`].
    pub fn refused(&self, e: &ScenarioError) -> SourceError {
        self.invalid(&e.key, &e.message)
    }
}
