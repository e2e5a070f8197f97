//! Strict readers for the `[theta, q]` rows of `target.kappa`, `initial.kappa`,
//! `initial.dkappa` and the row form of `controller.k1` and `controller.k2`. A plain `[f64; 2]` lets TOML drop the entries after the second one
//! without a word; these readers count every entry of a row and refuse a row that is not
//! exactly two numbers. The key and the row index (`target.kappa[0]`) come from the
//! path of the error (see [`Scenario::parse`](super::Scenario::parse)).

use std::fmt;

use serde::Deserializer;
use serde::de::{DeserializeSeed, Error, IgnoredAny, SeqAccess, Visitor};

use super::schema::GainSpec;

/// An array of rows.
pub(super) fn rows<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
    d.deserialize_seq(Rows)
}

/// An optional array of rows: absent, `null` (JSON) or the rows.
pub(super) fn optional_rows<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<[f64; 2]>>, D::Error> {
    d.deserialize_option(Optional)
}

/// A gain: one number, or an array of rows.
pub(super) fn gain<'de, D: Deserializer<'de>>(d: D) -> Result<GainSpec, D::Error> {
    d.deserialize_any(Gain)
}

struct Gain;

impl<'de> Visitor<'de> for Gain {
    type Value = GainSpec;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a number, or an array of [theta, q] rows (one per segment)")
    }

    fn visit_f64<E: Error>(self, v: f64) -> Result<Self::Value, E> {
        Ok(GainSpec::Uniform(v))
    }

    fn visit_i64<E: Error>(self, v: i64) -> Result<Self::Value, E> {
        Ok(GainSpec::Uniform(v as f64))
    }

    fn visit_u64<E: Error>(self, v: u64) -> Result<Self::Value, E> {
        Ok(GainSpec::Uniform(v as f64))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Self::Value, A::Error> {
        Rows.visit_seq(seq).map(GainSpec::Rows)
    }
}

struct Optional;

impl<'de> Visitor<'de> for Optional {
    type Value = Option<Vec<[f64; 2]>>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        Rows.expecting(f)
    }

    fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
        Ok(None)
    }

    fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
        Ok(None)
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(Rows).map(Some)
    }
}

struct Rows;

impl<'de> Visitor<'de> for Rows {
    type Value = Vec<[f64; 2]>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of [theta, q] rows")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        while let Some(row) = seq.next_element_seed(Row)? {
            out.push(row);
        }
        Ok(out)
    }
}

/// One row: exactly two numbers.
struct Row;

impl<'de> DeserializeSeed<'de> for Row {
    type Value = [f64; 2];

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for Row {
    type Value = [f64; 2];

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a row of 2 numbers [theta, q]")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut row = [0.0; 2];
        let mut found = 0;
        for slot in &mut row {
            match seq.next_element::<f64>()? {
                Some(v) => *slot = v,
                None => break,
            }
            found += 1;
        }
        if found == 2 {
            // Count (without reading) whatever follows, so the message says how many.
            while seq.next_element::<IgnoredAny>()?.is_some() {
                found += 1;
            }
        }
        if found != 2 {
            return Err(A::Error::custom(format_args!("expected 2 numbers [theta, q], found {found}")));
        }
        Ok(row)
    }
}
