//! An arm of `N` lumped curvature segments and the layout of its state vector.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, require_finite};
use crate::model::Segment;

/// A serial chain of `N ≥ 1` segments (Fig. 2), each with its own parameters.
///
/// The paper's arm is uniform ([`Arm::uniform`]); per-segment parameters are allowed
/// ([`Arm::new`]).
///
/// # State layout
/// The closed-loop state of an arm is a flat vector of `4N` numbers, positions first:
///
/// ```text
/// y = [κ_θ1, κ_q1, κ_θ2, κ_q2, …, κ_θN, κ_qN,  κ̇_θ1, κ̇_q1, …, κ̇_θN, κ̇_qN]
/// ```
///
/// so `κ_i` (eq. 6) is `y[2i..2i+2]` and `κ̇_i` is `y[2N+2i..2N+2i+2]` (0-based `i`).
/// This is the standard first-order form `y = (x, ẋ)` of a second-order system, which the
/// semi-implicit Euler integrator relies on. [`ArmState`] wraps such a vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Segment>", into = "Vec<Segment>")]
pub struct Arm {
    segments: Vec<Segment>,
}

impl Arm {
    /// An arm made of the given segments, base first.
    ///
    /// # Errors
    /// [`Error::NoSegments`] for an empty list.
    pub fn new(segments: Vec<Segment>) -> Result<Self> {
        if segments.is_empty() {
            return Err(Error::NoSegments);
        }
        Ok(Arm { segments })
    }

    /// `n` identical segments: the paper's arm.
    ///
    /// # Errors
    /// [`Error::NoSegments`] when `n = 0`.
    pub fn uniform(n: usize, segment: Segment) -> Result<Self> {
        Arm::new(vec![segment; n])
    }

    /// `n` segments of the documented default plant ([theory §1](crate::theory#1-plant)).
    ///
    /// # Errors
    /// [`Error::NoSegments`] when `n = 0`.
    pub fn paper(n: usize) -> Result<Self> {
        Arm::uniform(n, Segment::default())
    }

    /// Number of segments `N`.
    pub fn n_segments(&self) -> usize {
        self.segments.len()
    }

    /// Length of the closed-loop state vector, `4N`.
    pub fn state_dim(&self) -> usize {
        4 * self.segments.len()
    }

    /// The segments, base first.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Segment `i` (0-based), if it exists.
    pub fn segment(&self, i: usize) -> Option<&Segment> {
        self.segments.get(i)
    }

    /// `true` when every segment has the same parameters.
    pub fn is_uniform(&self) -> bool {
        self.segments.windows(2).all(|w| w[0] == w[1])
    }

    /// `true` when some segment has `EI* ≤ 0` (open-loop unstable, see [`Segment`]).
    pub fn is_open_loop_unstable(&self) -> bool {
        self.segments.iter().any(Segment::is_open_loop_unstable)
    }

    /// Total backbone length `Σ l_i`.
    pub fn total_length(&self) -> f64 {
        self.segments.iter().map(Segment::length).sum()
    }

    /// Checks that a per-segment list (`field`) has one entry per segment.
    pub(crate) fn check_len(&self, field: &str, found: usize) -> Result<()> {
        if found == self.n_segments() {
            Ok(())
        } else {
            Err(Error::DimensionMismatch { field: field.to_owned(), expected: self.n_segments(), found })
        }
    }
}

impl TryFrom<Vec<Segment>> for Arm {
    type Error = Error;
    fn try_from(segments: Vec<Segment>) -> Result<Self> {
        Arm::new(segments)
    }
}

impl From<Arm> for Vec<Segment> {
    fn from(arm: Arm) -> Self {
        arm.segments
    }
}

/// Flattens per-segment 2-vectors `[κ_θi, κ_qi]` into `[κ_θ1, κ_q1, κ_θ2, …]`, checking
/// that every entry is finite. `field` names the input in errors.
pub(crate) fn flatten_finite(field: &str, per_segment: &[Vector2<f64>]) -> Result<Vec<f64>> {
    let mut flat = Vec::with_capacity(2 * per_segment.len());
    for (i, v) in per_segment.iter().enumerate() {
        for (c, name) in ["theta", "q"].iter().enumerate() {
            // The name is formatted only for an error (a Monte Carlo run builds its
            // controllers' targets through here).
            if !v[c].is_finite() {
                require_finite(&format!("{field}[{i}].{name}"), v[c])?;
            }
            flat.push(v[c]);
        }
    }
    Ok(flat)
}

/// A closed-loop state `(κ, κ̇)` of an arm, in the layout documented on [`Arm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    y: Vec<f64>,
}

impl ArmState {
    /// The vertical arm at rest (`κ = κ̇ = 0`), the paper's initial position.
    pub fn at_rest(n_segments: usize) -> Self {
        ArmState { y: vec![0.0; 4 * n_segments] }
    }

    /// A state from per-segment curvatures `κ_i = (κ_θi, κ_qi)` and their rates.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when the lists differ in length or are empty-vs-not,
    /// [`Error::InvalidParameter`] for a non-finite entry.
    pub fn new(kappa: &[Vector2<f64>], dkappa: &[Vector2<f64>]) -> Result<Self> {
        if kappa.len() != dkappa.len() {
            return Err(Error::DimensionMismatch {
                field: "dkappa".into(),
                expected: kappa.len(),
                found: dkappa.len(),
            });
        }
        let mut y = flatten_finite("kappa", kappa)?;
        y.extend(flatten_finite("dkappa", dkappa)?);
        Ok(ArmState { y })
    }

    /// A state at rest with curvatures `kappa`.
    ///
    /// # Errors
    /// As [`ArmState::new`].
    pub fn from_kappa(kappa: &[Vector2<f64>]) -> Result<Self> {
        ArmState::new(kappa, &vec![Vector2::zeros(); kappa.len()])
    }

    /// Wraps a flat state vector of length `4N`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if the length is not a positive multiple of 4.
    pub fn from_vec(y: Vec<f64>) -> Result<Self> {
        if y.is_empty() || y.len() % 4 != 0 {
            return Err(Error::DimensionMismatch {
                field: "state".into(),
                expected: 4 * (y.len() / 4).max(1),
                found: y.len(),
            });
        }
        Ok(ArmState { y })
    }

    /// Number of segments `N`.
    pub fn n_segments(&self) -> usize {
        self.y.len() / 4
    }

    /// `κ_i` of segment `i` (0-based). Panics if `i ≥ N`.
    pub fn kappa(&self, i: usize) -> Vector2<f64> {
        Vector2::new(self.y[2 * i], self.y[2 * i + 1])
    }

    /// `κ̇_i` of segment `i` (0-based). Panics if `i ≥ N`.
    pub fn dkappa(&self, i: usize) -> Vector2<f64> {
        let o = 2 * self.n_segments();
        Vector2::new(self.y[o + 2 * i], self.y[o + 2 * i + 1])
    }

    /// All curvatures `[κ_θ1, κ_q1, …]` (length `2N`).
    pub fn kappa_flat(&self) -> &[f64] {
        &self.y[..2 * self.n_segments()]
    }

    /// All curvature rates `[κ̇_θ1, κ̇_q1, …]` (length `2N`).
    pub fn dkappa_flat(&self) -> &[f64] {
        &self.y[2 * self.n_segments()..]
    }

    /// The flat state vector (length `4N`).
    pub fn as_slice(&self) -> &[f64] {
        &self.y
    }

    /// Consumes the state, returning the flat vector.
    pub fn into_vec(self) -> Vec<f64> {
        self.y
    }
}
