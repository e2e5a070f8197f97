//! The crate's theory document (`docs/theory.md`), rendered here so the API docs can link
//! into it.
#![doc = include_str!("../docs/theory.md")]
