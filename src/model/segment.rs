//! Physical parameters of one lumped curvature segment (eqs. 2, 4, 5).

use serde::{Deserialize, Serialize};

use crate::error::{Result, require_non_negative, require_positive};

/// The raw, unvalidated parameters of a segment: a plain record for building a [`Segment`]
/// with named fields. Its [`Default`] is the crate's documented default plant ([theory §1](crate::theory#1-plant)):
/// `EI = 2.0, c = 0.8, l = 0.5, I_p = 0.05, b = 0.5`.
///
/// The paper prints only `EI ≈ 2` (with the unit misprinted as N·m³; it is N·m²) and
/// `k_el = 0.8 N·m/rad` (read as `c`); it never prints `I_p`, `b` or `l`, so those defaults
/// are the crate's choice.
///
/// Read by serde (a scenario's `[plant]` table), a missing key takes the default plant's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentParams {
    /// Rotational inertia density coefficient `I_p` (eq. 2). Must be finite and > 0.
    /// Read and written as `inertia`, the key of a scenario's `[plant]` table.
    #[serde(rename = "inertia")]
    pub inertia_density: f64,
    /// Equivalent damping coefficient `b` (eq. 2). Must be finite and ≥ 0.
    pub damping: f64,
    /// Equivalent elastic coefficient `c` (eqs. 4–5; the paper's `k_el`). Finite and ≥ 0.
    pub elastic: f64,
    /// Equivalent bending stiffness `EI` in N·m² (eqs. 4–5). Must be finite and > 0.
    pub stiffness: f64,
    /// Segment length `l` in m (eqs. 2, 4, 5). Must be finite and > 0.
    pub length: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams { inertia_density: 0.05, damping: 0.5, elastic: 0.8, stiffness: 2.0, length: 0.5 }
    }
}

/// A validated segment: the parameters of eq. (2) plus the derived `EI*` (eq. 4) and `c*`
/// (eq. 5). A `Segment` that exists is valid; build one with [`Segment::new`].
///
/// `EI* = EI/l − (l/2)c` may be zero or negative (long, soft segments): the open-loop plant
/// is then unstable, which feedback can still correct. That is *not* an input error; check
/// [`Segment::is_open_loop_unstable`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SegmentParams", into = "SegmentParams")]
pub struct Segment {
    params: SegmentParams,
    effective_stiffness: f64,
    input_gain: f64,
    /// `2/l` and `1/I_p`, precomputed: [`Segment::acceleration`] runs in every stage of
    /// every step, and dividing there cost two divisions per component per evaluation.
    two_over_length: f64,
    inverse_inertia: f64,
}

impl Segment {
    /// Validates `params` and derives `EI*` and `c*`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the field when
    /// `I_p`, `EI` or `l` is non-finite or ≤ 0, or `b` or `c` is non-finite or < 0.
    pub fn new(params: SegmentParams) -> Result<Self> {
        require_positive("inertia_density", params.inertia_density)?;
        require_non_negative("damping", params.damping)?;
        require_non_negative("elastic", params.elastic)?;
        require_positive("stiffness", params.stiffness)?;
        require_positive("length", params.length)?;
        let SegmentParams { elastic: c, stiffness: ei, length: l, .. } = params;
        Ok(Segment {
            params,
            effective_stiffness: ei / l - 0.5 * l * c,
            input_gain: l * c / ei,
            two_over_length: 2.0 / l,
            inverse_inertia: 1.0 / params.inertia_density,
        })
    }

    /// The raw parameters this segment was built from.
    pub fn params(&self) -> SegmentParams {
        self.params
    }

    /// `I_p`, the rotational inertia density (eq. 2).
    pub fn inertia_density(&self) -> f64 {
        self.params.inertia_density
    }

    /// `b`, the equivalent damping (eq. 2).
    pub fn damping(&self) -> f64 {
        self.params.damping
    }

    /// `c`, the equivalent elastic coefficient (eqs. 4–5).
    pub fn elastic(&self) -> f64 {
        self.params.elastic
    }

    /// `EI`, the bending stiffness (eqs. 4–5).
    pub fn stiffness(&self) -> f64 {
        self.params.stiffness
    }

    /// `l`, the segment length (eq. 2).
    pub fn length(&self) -> f64 {
        self.params.length
    }

    /// `EI* = EI/l − (l/2)c` (eq. 4), the effective stiffness of the lumped model.
    /// Zero or negative for long, soft segments.
    pub fn effective_stiffness(&self) -> f64 {
        self.effective_stiffness
    }

    /// `c* = l c / EI` (eq. 5), the gain from cable torque to curvature acceleration·I_p.
    /// Zero when `c = 0`: such a segment cannot be actuated.
    pub fn input_gain(&self) -> f64 {
        self.input_gain
    }

    /// `true` when `EI* ≤ 0`: without feedback the segment's curvature does not return to
    /// zero (the plant is open-loop unstable, or marginally so).
    pub fn is_open_loop_unstable(&self) -> bool {
        self.effective_stiffness <= 0.0
    }

    /// Eq. (2) solved for the curvature acceleration of one component,
    /// `κ̈ = (c*τ + (2/l)h − bκ̇ − EI*κ)/I_p`, given the torque `τ` and the h-term `h`.
    ///
    /// The one evaluation of eq. (2) in the crate: the right-hand sides of
    /// [`ClosedLoop`](crate::ClosedLoop) and of the platform's plant call it, in exactly this
    /// operation order (with `1/I_p` as a product), so they agree bit for bit.
    #[inline(always)]
    pub fn acceleration(&self, kappa: f64, dkappa: f64, h: f64, tau: f64) -> f64 {
        (self.input_gain * tau + self.two_over_length * h
            - self.params.damping * dkappa
            - self.effective_stiffness * kappa)
            * self.inverse_inertia
    }

    /// Eq. (2) at rest (`κ̇ = κ̈ = 0`): the net generalised force `c*τ + (2/l)h − EI*κ`
    /// of one component, zero at a static equilibrium.
    pub fn static_residual(&self, kappa: f64, h: f64, tau: f64) -> f64 {
        self.input_gain * tau + self.two_over_length * h - self.effective_stiffness * kappa
    }

    /// The torque that holds one component at rest at `κ` against the h-term `h(κ, 0)`:
    /// the static balance (11), `τ_d = (EI*κ − (2/l)h)/c*`. Not finite when `c* = 0`
    /// (the segment cannot be actuated); callers check [`Segment::input_gain`].
    pub fn holding_torque(&self, kappa: f64, h: f64) -> f64 {
        (self.effective_stiffness * kappa - self.two_over_length * h) / self.input_gain
    }

    /// The closed-loop stiffness `EI* + c*k1` of eq. (2) under the PD law (15).
    pub fn closed_loop_stiffness(&self, k1: f64) -> f64 {
        self.effective_stiffness + self.input_gain * k1
    }

    /// The closed-loop damping `b + c*k2` of eq. (2) under the PD law (15).
    pub fn closed_loop_damping(&self, k2: f64) -> f64 {
        self.params.damping + self.input_gain * k2
    }

    /// The linear part of eq. (2) under the PD law (15) for one component, as the matrix
    /// acting on `(κ, κ̇)`: `[[0, 1], [−(EI* + c*k1)/I_p, −(b + c*k2)/I_p]]`. With
    /// `k1 = k2 = 0` it is the open-loop plant (a torque held constant enters as forcing).
    pub fn linear_block(&self, k1: f64, k2: f64) -> [[f64; 2]; 2] {
        let ip = self.params.inertia_density;
        [[0.0, 1.0], [-self.closed_loop_stiffness(k1) / ip, -self.closed_loop_damping(k2) / ip]]
    }

    /// How the h-term enters the acceleration of eq. (2): `∂κ̈/∂h = 2/(l I_p)`.
    pub fn h_gain(&self) -> f64 {
        self.two_over_length * self.inverse_inertia
    }
}

impl Default for Segment {
    /// The documented default plant ([theory §1](crate::theory#1-plant)), `EI* = 3.8`, `c* = 0.2`.
    fn default() -> Self {
        // The defaults are a valid parameter set (tests/model.rs builds it).
        Segment::new(SegmentParams::default()).expect("the default segment parameters are valid")
    }
}

impl TryFrom<SegmentParams> for Segment {
    type Error = crate::Error;
    fn try_from(params: SegmentParams) -> Result<Self> {
        Segment::new(params)
    }
}

impl From<Segment> for SegmentParams {
    fn from(segment: Segment) -> Self {
        segment.params
    }
}
