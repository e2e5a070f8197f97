//! Reading and writing scenario texts (feature `scenario-files`). Errors name the key
//! through `serde_path_to_error`, which follows the schema as serde reads it, and TOML
//! errors carry the line from toml's own spans.

use std::ops::Range;

use super::schema::Scenario;

/// Where a scenario text could not be read: `key (line N): message`, each part where known.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ParseError {
    /// The key path of the bad value (`controller.k1`, `target.kappa[0]`,
    /// `segment[1].length`; indices 0-based), when the error is about one value or table.
    pub key: Option<String>,
    /// 1-based line of the error, where the parser reports one.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for ParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (&self.key, self.line) {
            (Some(key), Some(line)) => write!(f, "{key} (line {line}): {}", self.message),
            (Some(key), None) => write!(f, "{key}: {}", self.message),
            (None, Some(line)) => write!(f, "line {line}: {}", self.message),
            (None, None) => f.write_str(&self.message),
        }
    }
}

/// The format of a scenario text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// TOML.
    Toml,
    /// JSON.
    Json,
}

impl Format {
    /// By file extension (`.toml`, `.json`), else by content: JSON starts with `{`.
    pub fn detect(path: Option<&std::path::Path>, text: &str) -> Format {
        match path.and_then(|p| p.extension()).and_then(|e| e.to_str()) {
            Some("json") => Format::Json,
            Some("toml") => Format::Toml,
            _ if text.trim_start().starts_with('{') => Format::Json,
            _ => Format::Toml,
        }
    }

    /// The 1-based line of `text` where `key` (a path as in [`ParseError::key`] or
    /// [`ScenarioError::key`](super::ScenarioError::key)) is set, read with toml's own
    /// parser, so dotted keys, inline tables and multi-line arrays are found too. For a key
    /// the text leaves at its default, the line of the nearest table that is written out.
    /// `None` for JSON and for a text that does not parse.
    pub fn line_of(self, text: &str, key: &str) -> Option<usize> {
        if self == Format::Json {
            return None;
        }
        let document = toml::de::DeTable::parse(text).ok()?;
        let root = toml::Spanned::new(document.span(), toml::de::DeValue::Table(document.into_inner()));
        let mut node = &root;
        let mut span = None;
        for step in key_steps(key) {
            let next = match step {
                Step::Key(k) => node.get_ref().get(k),
                Step::Index(i) => node.get_ref().get(i),
            };
            let Some(next) = next else { break };
            span = Some(next.span());
            node = next;
        }
        span.map(|s| line_at(text, s))
    }
}

/// One step of a key path.
enum Step<'k> {
    Key(&'k str),
    Index(usize),
}

/// `segment[1].length` → `segment`, `1`, `length`.
fn key_steps(key: &str) -> impl Iterator<Item = Step<'_>> {
    key.split('.').flat_map(|part| {
        let mut pieces = part.split('[');
        let name = pieces.next().filter(|n| !n.is_empty()).map(Step::Key);
        name.into_iter().chain(pieces.filter_map(|p| p.trim_end_matches(']').parse().ok().map(Step::Index)))
    })
}

/// The 1-based line of the start of `span` in `text`.
fn line_at(text: &str, span: Range<usize>) -> usize {
    let start = span.start.min(text.len());
    text.as_bytes()[..start].iter().filter(|&&b| b == b'\n').count() + 1
}

/// The key of a `serde_path_to_error` path: `None` for the document itself.
fn path_key(path: &serde_path_to_error::Path) -> Option<String> {
    let key = path.to_string();
    (key != "." && !key.is_empty()).then_some(key)
}

impl Scenario {
    /// Parses a scenario from TOML or JSON text. Unknown keys, wrong types and missing
    /// keys are errors naming the key; values are checked later by [`Scenario::prepare`].
    ///
    /// # Errors
    /// [`ParseError`] with the key, the line and the message.
    pub fn parse(text: &str, format: Format) -> Result<Scenario, ParseError> {
        if text.trim().is_empty() {
            return Err(ParseError { key: None, line: None, message: "the scenario is empty".into() });
        }
        match format {
            Format::Toml => {
                let toml_error = |key: Option<String>, e: toml::de::Error| ParseError {
                    key,
                    line: e.span().map(|s| line_at(text, s)),
                    message: e.message().trim().to_owned(),
                };
                let de = toml::Deserializer::parse(text).map_err(|e| toml_error(None, e))?;
                serde_path_to_error::deserialize(de).map_err(|e| {
                    let key = path_key(e.path());
                    toml_error(key, e.into_inner())
                })
            }
            Format::Json => {
                let json_error = |key: Option<String>, e: serde_json::Error| ParseError {
                    key,
                    line: (e.line() > 0).then_some(e.line()),
                    // serde_json appends " at line L column C"; the line is reported apart.
                    message: e.to_string().split(" at line ").next().unwrap_or_default().to_owned(),
                };
                let mut de = serde_json::Deserializer::from_str(text);
                let scenario = serde_path_to_error::deserialize(&mut de).map_err(|e| {
                    let key = path_key(e.path());
                    json_error(key, e.into_inner())
                })?;
                de.end().map_err(|e| json_error(None, e))?;
                Ok(scenario)
            }
        }
    }

    /// The scenario as TOML: a template to edit, with only the keys the run uses and
    /// numbers in their shortest readable form (`1e-8`, not `0.00000001`). Read back, it
    /// gives the same run bit for bit.
    pub fn to_toml(&self) -> String {
        // Serialising plain data with finite floats cannot fail.
        let text = toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"));
        readable_numbers(&text)
    }

    /// The scenario as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

/// `text` with every float outside quotes rewritten by [`readable`].
fn readable_numbers(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut token = String::new();
    let flush = |token: &mut String, out: &mut String| {
        match token.parse::<f64>() {
            Ok(v) if token.contains('.') || token.contains(['e', 'E']) => out.push_str(&readable(v)),
            _ => out.push_str(token),
        }
        token.clear();
    };
    for ch in text.chars() {
        if !in_string && (ch.is_ascii_alphanumeric() || matches!(ch, '.' | '+' | '-' | '_')) {
            token.push(ch);
            continue;
        }
        flush(&mut token, &mut out);
        if ch == '"' {
            in_string = !in_string;
        }
        out.push(ch);
    }
    flush(&mut token, &mut out);
    out
}

/// The shortest text that reads back as `v` bit for bit, in scientific notation for very
/// small or large magnitudes, and always a TOML float (`20.0`, not `20`).
fn readable(v: f64) -> String {
    let a = v.abs();
    if v != 0.0 && v.is_finite() && !(1e-4..1e15).contains(&a) {
        format!("{v:e}")
    } else if v.is_finite() && v == v.trunc() {
        format!("{v:.1}")
    } else {
        format!("{v}")
    }
}
