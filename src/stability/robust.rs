//! The loop certificate over a box of plant parameters ([`ParameterBox`]): one claim for
//! every plant whose segments' `I_p, b, c, EI, l` lie anywhere in their intervals, each
//! segment independently ([theory §12](crate::theory#12-uncertain-plant-parameters)).
//!
//! # The claim
//!
//! For the continuous, unsaturated loop as configured (the PD law with its feedforward `τ_d`
//! computed on the **nominal** arm), every plant of the box, every admissible `h` (as in the
//! [loop certificate](super::loop_cert): relative to the configured h-model `h_m` on the
//! nominal arm, with the effective `(η0, η1, η2)`) and every initial state: for each cell
//! `C` of the returned partition of the box and every plant whose segments all lie in `C`,
//!
//! ```text
//! V_C(t) ≤ gain · e^(−rate_C·t) · V_C(0) + v_inf_C,   V_C = Σ_i Σ_c z_icᵀ P_C,i z_ic,   z_ic = (κ_ic − center_ic, κ̇_ic),
//! ```
//!
//! and for every plant of the box (segments in different cells included), with `V` built
//! from the `P` of the cell each segment's parameters lie in,
//! `V(t) ≤ gain · e^(−rate·t) · V(0) + v_inf`, `rate = min_C rate_C`. Every equilibrium of
//! every such plant satisfies `V ≤ v_inf` (a trajectory resting there obeys the bound as
//! `t → ∞`), so `center` and `v_inf` cover the equilibria that the nominal `τ_d` moves.
//!
//! Admissibility is measured against the h-model on the **nominal** arm.
//!
//! # Uncertain lengths
//!
//! An h-model that reads the lengths (`SineViscous` through `sin(lκ)`, `Gravity` through
//! `θ = Σ l κ_θ`; both bounds scale with `max l`) is, on a plant of another length, a
//! different function. With an uncertain length `[lo, hi]` the model is therefore bounded
//! over every length in the box ([`HModel::over_lengths`]): its class with `max l = hi`,
//! and the largest shift `‖h(arm′; κ_d, 0) − h(arm; κ_d, 0)‖` of its value at the target.
//! With the model's own bound, that class (times `scale`) is the one certified; an explicit
//! `[uncertainty]` bound must cover it, or the loop is refused (the plants run the
//! configured h, so a proof for other h is not theirs). Either way `η0` grows by the shift
//! (times `scale`), so that the plant's own `h` on its own lengths is admissible. A model
//! that cannot bound itself over lengths is refused with that reason.
//!
//! # Why vertices suffice
//!
//! Per component, with `e = κ − center`, the plant of segment `i` gives
//! `ẋ = A x + B (w_c + d)`, `A = [[0, 1], [−a0, −a1]]`, `B = (0, b2)`,
//!
//! ```text
//! a0 = (EI* + c*k1)/I_p,   a1 = (b + c*k2)/I_p,   b2 = (2/l)/I_p,
//! ```
//!
//! the coefficients of eq. (12) under the PD law (15). For a fixed `P`, σ and multiplier the
//! S-procedure matrix `M = [[P(A + σI) + (A + σI)ᵀP + Q, PB], [BᵀP, −1]]` is **affine in
//! `(a0, a1, b2)`** (see the `tight` module), so `M ⪯ 0` at the vertices of a polytope
//! implies `M ⪯ 0` on all of it. The polytope used encloses the image of the cell:
//! `EI* = EI/l − lc/2` and `c* = lc/EI` are monotone in each of `EI, c, l`, so their
//! ranges over the cell are exact at its corners, as are those of `b` and `2/l`; the map
//! `(EI*, c*, b, 2/l) ↦ (EI* + k1c*, b + k2c*, 2/l)` is linear, so the image of the box of
//! those ranges is the hull of its corners' images; and multiplying a point of that hull by
//! `1/I_p ∈ [1/I_p,hi, 1/I_p,lo]` stays in the hull of the products at the two ends. The
//! vertices are therefore `(EI* + k1c*, b + k2c*, 2/l)/I_p` over the corners of the ranges
//! (at most 32). Each vertex is checked with the tight check's verification at `P`'s own
//! scale (a rounding allowance included), and the cell's σ is the worst vertex's.
//!
//! The polytope is per component loop: a segment whose θ and q gains differ has one
//! polytope (and one `P`) per component, each from that component's `(k1, k2)`; a cell's
//! `p` is `[P_θ, P_q]` per segment in every case, the same matrix twice when the
//! components share their gains.
//!
//! A per-component class (`ComponentSum`, `ComponentBoth`) is verified through the stacked
//! class with the same constants, which contains it: sound, and at most as tight as the
//! loop certificate's exact per-component check of a single plant.
//!
//! The class constraints are sums over components with one multiplier, so every cell uses
//! the same multiplier (the one of the tight certificate of the worst plant found): then the
//! matrices of different cells can be mixed between segments.
//!
//! # Equilibria and offsets
//!
//! `center` `c` is the rest point of the nominal configured loop. Around it the true plant
//! of segment `i` sees the constant disturbance of the loop certificate plus the residual
//! of eq. (2) at rest for **that** plant: `d = (l/2)F(c)`, per component
//!
//! ```text
//! d_k = g1 τ_c,k + h_m,k(c, 0) − g2 c_k,    g1 = l²c/(2EI) = (l/2)c*,    g2 = EI/2 − l²c/4 = (l/2)EI*,
//! ```
//!
//! `τ_c` the law's torque at rest at `c`. `g1` and `g2` are monotone in `EI, c, l`, so their
//! ranges over a cell are exact at its corners, and `d_k` is affine in `(g1, g2)`: its
//! largest `|d_k|` over the cell is at a corner of that rectangle. So
//! `offset_C = η0 + η1‖c − κ_d‖ + ‖h_m(c, 0) − h_m(κ_d, 0)‖ + (Σ_k max_C d_k²)^½`, and the
//! input-to-state step of the loop certificate gives, with `β_C = max b2²·P_22` over the
//! vertices, `r = √β_C·offset_C/σ_C`, `rate = 2σ_C`, `gain = 2`, `v_inf = 2r²` (`gain = 1`,
//! `v_inf = 0` when `offset_C = 0`). The box-wide `v_inf` uses the whole box's offset, the
//! largest `β` and the smallest σ.
//!
//! # Branch and bound
//!
//! The box's corners and centre are checked first: a plant whose own (tight) check fails
//! refuses the box and is reported as `worst_plant`. Each cell gets a `P` per loop (the
//! tight certificate of the cell's centre plant, rescaled, else a shape search), verified at
//! the cell's vertices. A cell that does not verify is split along its relatively widest
//! interval after its centre plant is checked. Once every cell verifies, the cell of lowest
//! rate is split while that rate is below `(1 − tolerance)` times the lowest per-plant rate
//! seen (an upper bound on the robust rate); with a [required rate](RobustCertifier::required_rate)
//! `R` it is split instead while that rate is below `R` (every plant seen reaches `R`, so a finer
//! partition may still certify it), whatever the tolerance, and no further once it reaches `R`.
//! Reaching the cell budget before either happens, with a cell still
//! unverified or with every cell verified at a rate below that target, gives the verdict
//! "undecided after N cells" (`certified = false`, rate 0): never a pass at a rate the search
//! did not bring within its tolerance.
//!
//! # What is refused
//!
//! Sampled (zero-order hold) and saturated loops over a box with intervals: `e^{AT}` and the
//! sector region are not affine in the plant coefficients, so the vertex argument does not
//! carry over; they are refused with that reason, never passed. Over a box that is one point
//! (no intervals) the certificate of such a loop is the loop certificate
//! ([`LoopCertifier`]) itself, as the single cell, so that gain design covers every loop the
//! loop certificate covers.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::control::{Controller, Gains};
use crate::error::{Error, Result};
use crate::model::{
    Arm, ArmState, HModel, PARAMETER_NAMES, ParameterBox, Segment, SegmentBox, SegmentParams, params_from_array,
};
use crate::stability::hinf::sym2_eigenvalues;
use crate::stability::loop_cert::{FixedStep, bound_covers, configured, h_outside_reason, optimise_shape};
use crate::stability::rules::{TuningRules, WorstCase};
use crate::stability::tight::{Mat2, Weights, lyapunov_candidate, sigma_at_unit_multiplier};
use crate::stability::{Assumption, Certifier, LoopCertifier, LoopUncertainty, golden_section};

/// The default relative tolerance of the branch and bound on the rate.
pub const ROBUST_TOLERANCE: f64 = 0.02;

/// The default cell budget of the branch and bound.
pub const MAX_CELLS: usize = 256;

/// One plant: the five parameters of a segment, by their scenario keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantPoint {
    /// `I_p`.
    pub inertia: f64,
    /// `b`.
    pub damping: f64,
    /// `c`.
    pub elastic: f64,
    /// `EI`.
    pub stiffness: f64,
    /// `l`.
    pub length: f64,
}

impl From<SegmentParams> for PlantPoint {
    fn from(p: SegmentParams) -> Self {
        PlantPoint {
            inertia: p.inertia_density,
            damping: p.damping,
            elastic: p.elastic,
            stiffness: p.stiffness,
            length: p.length,
        }
    }
}

/// The refusal of an h-model that cannot bound itself over an uncertain length.
const CANNOT_BOUND_OVER_LENGTHS: &str = "the h-model cannot bound itself over the uncertain segment length \
     (HModel::over_lengths), so no bound can be checked on every plant of the box; make the length exact";

/// One cell of the partition and its certificate (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustCell {
    /// `[lo, hi]` of every uncertain parameter, by its scenario key.
    #[serde(rename = "box")]
    pub cell: BTreeMap<String, [f64; 2]>,
    /// The rest point `[κ_θ, κ_q]` per segment the error is measured from.
    pub center: Vec<[f64; 2]>,
    /// Per segment `[P_θ, P_q]` (unnormalised, multiplier 1).
    pub p: Vec<[Mat2; 2]>,
    /// The V-rate for every plant of the cell.
    pub rate: f64,
    /// The gain on `V(0)`.
    pub gain: f64,
    /// The floor.
    pub v_inf: f64,
    /// `None`: every initial state. `Some(r)` only for the one cell of a saturated loop
    /// whose loop certificate is local: the bound holds for `V(0) ≤ r`.
    pub region: Option<f64>,
}

/// The robust certificate of a loop over a parameter box (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustCertificate {
    /// `true` when every cell is certified.
    pub certified: bool,
    /// Why not, when not certified.
    pub reason: Option<String>,
    /// `min` over the cells of their rates (0 when not certified).
    pub rate: f64,
    /// The gain on `V(0)` for every plant of the box.
    pub gain: f64,
    /// The floor for every plant of the box, with `V` from the cells its segments lie in.
    pub v_inf: f64,
    /// The partition and its certificates (empty when not certified).
    pub cells: Vec<RobustCell>,
    /// The plant of lowest per-plant rate found, or the uncertifiable plant when refused
    /// for one (`None` when none was checked).
    pub worst_plant: Option<PlantPoint>,
    /// Cells examined by the branch and bound.
    pub cells_examined: usize,
    /// What the certificate assumes.
    pub assumes: Vec<String>,
}

/// The certifier of a configured loop over a parameter box.
///
/// ```
/// use flexarm::prelude::*;
/// use flexarm::model::ParameterBox;
/// use flexarm::stability::{LoopUncertainty, RobustCertifier};
///
/// let arm = Arm::paper(2)?;
/// let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
/// let h = SineViscous::new(-0.3, -0.1)?;
/// let pd = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h)?;
/// let plants = ParameterBox::new(Some([0.04, 0.07]), None, Some([0.64, 0.96]), Some([1.6, 2.4]), None)?;
/// let cert = RobustCertifier::new(&arm, &h, &pd, LoopUncertainty::model(), plants)?.certify()?;
/// assert!(cert.certified && cert.rate > 0.0);
/// # Ok::<(), flexarm::Error>(())
/// ```
pub struct RobustCertifier<'a> {
    /// The loop certifier of the nominal plant: it also holds the arm, h-model, law and
    /// uncertainty every cell is certified with.
    nominal: LoopCertifier<'a>,
    plants: ParameterBox,
    max_cells: usize,
    tolerance: f64,
    required: f64,
}

/// What every cell shares: the law, the bound, the center and the per-segment boxes.
struct Setup {
    /// The gains, per segment and component.
    gains: Gains,
    bound: crate::model::UncertaintyBound,
    /// The class the cells are verified for: `bound`, or the stacked class a per-component
    /// `bound` implies.
    stacked: crate::model::UncertaintyBound,
    weights: Weights,
    center: Vec<f64>,
    /// `τ_c` and `h_m(c, 0)` per component.
    tau_c: Vec<f64>,
    h_c: Vec<f64>,
    /// `η0 + η1‖c − κ_d‖ + ‖h_m(c, 0) − h_m(κ_d, 0)‖`.
    fixed_offset: f64,
    /// Per segment, its box (its own nominal where a parameter is exact).
    boxes: Vec<SegmentBox>,
    /// The component loops (flat index `k = 2i + c`): the first of each group of
    /// components with equal segment boxes and equal gains, and the group of each component.
    distinct: Vec<usize>,
    group: Vec<usize>,
    /// The uncertain parameters (indices into [`PARAMETER_NAMES`]).
    uncertain: Vec<usize>,
    /// The whole box as one cell.
    root: SegmentBox,
}

/// A cell's verified certificate.
struct CellCert {
    /// Per distinct component loop `P` (unit multiplier).
    p: Vec<Mat2>,
    sigma: f64,
    beta: f64,
    offset: f64,
}

impl<'a> RobustCertifier<'a> {
    /// The loop `controller` closes on the nominal `arm` with h-model `h`, and the box of
    /// plants `plants` around it.
    ///
    /// # Errors
    /// As [`LoopCertifier::new`]; [`Error::InvalidParameter`] naming the parameter when a
    /// nominal value lies outside its interval.
    pub fn new(
        arm: &'a Arm,
        h: &'a dyn HModel,
        controller: &'a dyn Controller,
        uncertainty: LoopUncertainty,
        plants: ParameterBox,
    ) -> Result<Self> {
        let nominal = LoopCertifier::new(arm, h, controller, uncertainty)?;
        plants.check_nominal(arm)?;
        Ok(RobustCertifier { nominal, plants, max_cells: MAX_CELLS, tolerance: ROBUST_TOLERANCE, required: 0.0 })
    }

    /// The configured start ([`LoopCertifier::initial_state`]). It matters only for a box
    /// that is one point on a saturated loop: its loop certificate may be local, and covers
    /// the run only if its region holds the start. The branch and bound over a box certifies
    /// every initial state.
    ///
    /// # Errors
    /// As [`LoopCertifier::initial_state`].
    pub fn initial_state(mut self, initial: ArmState) -> Result<Self> {
        self.nominal = self.nominal.initial_state(initial)?;
        Ok(self)
    }

    /// The configured run takes fixed steps: as [`LoopCertifier::fixed_step`], checked on
    /// every corner plant of the box (a certificate it fails is refused).
    pub fn fixed_step(mut self, step: FixedStep) -> Self {
        self.nominal = self.nominal.fixed_step(step);
        self
    }

    /// The cell budget (default [`MAX_CELLS`]).
    pub fn max_cells(mut self, cells: usize) -> Self {
        self.max_cells = cells.max(1);
        self
    }

    /// Ask only whether the box certifies `rate` (as gain design asks): stop as soon as a
    /// plant of the box is found whose own rate is below it (`certified = false`, that plant
    /// as `worst_plant`), refine no further once every cell certifies it, and keep refining
    /// while it does not (the tolerance does not stop it; the cell budget does, with the
    /// verdict "undecided"). Default 0: the full search to the tolerance.
    pub fn required_rate(mut self, rate: f64) -> Self {
        self.required = rate.max(0.0);
        self
    }

    /// The relative tolerance of the rate (default [`ROBUST_TOLERANCE`]).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `0 < tolerance < 1`.
    pub fn tolerance(mut self, tolerance: f64) -> Result<Self> {
        if !(tolerance > 0.0 && tolerance < 1.0) {
            return Err(Error::invalid("tolerance", tolerance, "must be in (0, 1)"));
        }
        self.tolerance = tolerance;
        Ok(self)
    }

    /// Per segment, its box (its own nominal where a parameter is exact).
    fn segment_boxes(&self) -> Vec<SegmentBox> {
        self.nominal.arm().segments().iter().map(|s| self.plants.segment_box(s.params())).collect()
    }

    fn refused(&self, reason: String, worst: Option<PlantPoint>, examined: usize) -> RobustCertificate {
        RobustCertificate {
            certified: false,
            reason: Some(reason),
            rate: 0.0,
            gain: 1.0,
            v_inf: 0.0,
            cells: Vec::new(),
            worst_plant: worst,
            cells_examined: examined,
            assumes: self.assumes(),
        }
    }

    fn below_required(&self, upper: f64) -> String {
        format!("a plant in the box has rate {upper:.6} < the required {}; see worst_plant", self.required)
    }

    fn assumes(&self) -> Vec<String> {
        let mut a: Vec<String> = [
            Assumption::PD_LAW,
            Assumption::H_IN_BOUND,
            Assumption::OFFSET_BOUND,
            Assumption::STACKED,
            Assumption::CONTINUOUS,
            Assumption::NO_SATURATION,
        ]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
        a.push(PLANT_IN_BOX.to_owned());
        a
    }

    /// The tuning rules ([`rules`](super::rules)) at rate `rate` with `k2 ≤ k2_limit` for
    /// this box and the class every plant of it satisfies, checked at the law's gains.
    /// They cover the continuous, unsaturated loop whatever the configured one is.
    ///
    /// # Errors
    /// [`Error::Unsupported`] when the law is not a PD law the certifiers see into, the
    /// h-model cannot bound itself over an uncertain length, or it lies outside the stated
    /// bound (gains that satisfy the rules would certify other h); as [`TuningRules::new`].
    pub fn tuning_rules(&self, rate: f64, k2_limit: f64) -> Result<TuningRules> {
        let description = self.nominal.controller().describe();
        let c = configured(&description).map_err(|r| Error::Unsupported(format!("law not certifiable: {r}")))?;
        if let Some(reason) = self.h_outside_bound() {
            return Err(Error::Unsupported(reason));
        }
        let (bound, _) =
            self.effective_bound(c.law.target).ok_or_else(|| Error::Unsupported(CANNOT_BOUND_OVER_LENGTHS.into()))?;
        let boxes = self.segment_boxes();
        let (k1, k2) = c.law.gains.as_uniform().ok_or_else(|| {
            Error::Unsupported("per-segment or per-component gains: the tuning rules are for one (k1, k2)".into())
        })?;
        TuningRules::new(WorstCase::new(&boxes, &bound)?, rate, k2_limit, k1, k2)
    }

    /// The robust certificate (see the [module docs](self)).
    ///
    /// # Errors
    /// As [`LoopCertifier::certify`].
    pub fn certify(&self) -> Result<RobustCertificate> {
        let mut cert = if self.plants.is_exact() && self.held_or_clamped() {
            self.point_certificate()?
        } else {
            match self.prepared() {
                Ok(setup) => self.branch_and_bound(&setup),
                Err(refusal) => *refusal,
            }
        };
        if cert.certified {
            // Every plant of the box runs with the configured fixed step; the step map's
            // growth is checked at the corners of each segment's box.
            let corners = |s: &Segment| box_corners(&self.plants.segment_box(s.params()));
            if let Some(reason) = self.nominal.fixed_step_leaves_the_flow_of(corners) {
                cert.certified = false;
                cert.reason = Some(reason);
            }
        }
        Ok(cert)
    }

    /// The lowest per-plant (tight) rate over the box's corners and centre, the plants the
    /// branch and bound checks first: an upper bound on the rate [`RobustCertifier::certify`]
    /// returns (the robust `P` of a cell is one candidate of each plant's own tight check),
    /// at a small fraction of its cost. 0 when one of those plants is not certifiable or the
    /// loop is refused. Gain design steers its `k2` search with it.
    ///
    /// # Errors
    /// As [`RobustCertifier::certify`].
    pub fn rate_bound(&self) -> Result<f64> {
        if self.plants.is_exact() && self.held_or_clamped() {
            return Ok(self.point_certificate()?.rate);
        }
        let Ok(setup) = self.prepared() else { return Ok(0.0) };
        let mut probe = Probe { worst: None, upper: f64::INFINITY };
        for x in &first_plants(&setup) {
            if probe.check(&setup, x).is_err() {
                return Ok(0.0);
            }
        }
        Ok(probe.upper)
    }

    /// Per segment, the lowest own (tight) rate of that segment alone, with its gains, over
    /// the corners and centre of its box, under the class every cell is verified for. The
    /// S-procedure condition is a sum over segments sharing σ and the multiplier, so a plant's
    /// rate is at most each of its segments' own: every entry bounds
    /// [`RobustCertifier::rate_bound`] (and the certified rate) from above, and depends only
    /// on that segment's box and gains. 0 for a segment with a plant that is not certifiable
    /// (or every segment when the loop is refused); a sampled or saturated loop over a box
    /// that is one point gives its loop certificate's rate for every segment. Gain design
    /// steers each segment's `k2` with it.
    ///
    /// # Errors
    /// As [`RobustCertifier::certify`].
    pub fn segment_rate_bounds(&self) -> Result<Vec<f64>> {
        let n = self.nominal.arm().n_segments();
        if self.plants.is_exact() && self.held_or_clamped() {
            // The loop certificate does not split into segments: its rate for each.
            return Ok(vec![self.point_certificate()?.rate; n]);
        }
        let Ok(setup) = self.prepared() else { return Ok(vec![0.0; n]) };
        let (k1, k2) = (setup.gains.k1_rows(), setup.gains.k2_rows());
        let own_rate = |i: usize, x: &[f64; 5]| -> f64 {
            let gains = Gains::per_component(&[k1[i]], &[k2[i]]);
            let arm = Segment::new(segment_at(&setup, i, x)).and_then(|seg| Arm::new(vec![seg]));
            let cert = arm.and_then(|arm| Certifier::with_gains(&arm, &gains?, setup.stacked)?.tight());
            cert.ok().filter(|c| c.certified).map_or(0.0, |c| c.rate)
        };
        let plants = first_plants(&setup);
        // Segments equal in box and gains have the same own rate: computed once.
        let same = |i: usize, j: usize| setup.boxes[i] == setup.boxes[j] && k1[i] == k1[j] && k2[i] == k2[j];
        let mut rates: Vec<f64> = Vec::with_capacity(n);
        for i in 0..n {
            let rate = match (0..i).find(|&j| same(i, j)) {
                Some(j) => rates[j],
                None => plants.iter().map(|x| own_rate(i, x)).fold(f64::INFINITY, f64::min),
            };
            rates.push(rate);
        }
        Ok(rates)
    }

    /// Why no gains can be certified for this loop and box, whatever their values: a law
    /// the certifiers cannot see into, or a sampled or saturated loop over a box with
    /// intervals (the vertex argument does not cover them; a box that is one point goes
    /// through the loop certificate instead). `None` when gains may be certified.
    pub fn refusal_for_any_gains(&self) -> Option<String> {
        if self.plants.is_exact() && self.held_or_clamped() { None } else { self.structural_refusal() }
    }

    /// The refusals of [`RobustCertifier::prepared`] that do not depend on the gains.
    fn structural_refusal(&self) -> Option<String> {
        let c = match configured(&self.nominal.controller().describe()) {
            Ok(c) => c,
            Err(reason) => return Some(format!("law not certifiable: {reason}")),
        };
        if let Some(t) = c.period {
            return Some(format!(
                "sampled loop (zero-order hold, T = {t} s): the robust certificate covers the continuous loop only \
                 (e^(AT) is not affine in the plant coefficients)"
            ));
        }
        if c.limit.is_some() {
            return Some(
                "torque saturation: the robust certificate covers the unsaturated loop only \
                 (the sector region is not affine in the plant coefficients)"
                    .to_owned(),
            );
        }
        self.h_outside_bound()
    }

    /// Why the configured h-model is not an admissible h on every plant of the box (its own
    /// bound, over the box's lengths when the length is uncertain, does not fit inside the
    /// effective one: an explicit `[uncertainty]` bound or a `scale` below 1), or `None`.
    /// The box's plants run the configured h, so a proof for other h is not theirs. Gain
    /// design refuses it before any search, naming `[uncertainty]`; a law the certifier
    /// cannot read has no target to check at, and is refused for that.
    pub(crate) fn h_outside_bound(&self) -> Option<String> {
        let description = self.nominal.controller().describe();
        let target = configured(&description).ok()?.law.target;
        // With an exact length the plants run the nominal model: the loop certificate's check.
        let Some(lengths) = self.uncertain_length() else { return self.nominal.h_outside_bound() };
        let Some((own, _)) = self.nominal.h().over_lengths(self.nominal.arm(), lengths, target) else {
            return Some(CANNOT_BOUND_OVER_LENGTHS.to_owned());
        };
        // The class `effective_bound` certifies over these lengths.
        let (stated, _) = self.nominal.uncertainty().effective(own);
        (!bound_covers(&stated, &own)).then(|| h_outside_reason(&stated, &own))
    }

    /// The segment length's interval when it is uncertain (wider than a point).
    fn uncertain_length(&self) -> Option<[f64; 2]> {
        self.plants.intervals()[4].filter(|[lo, hi]| hi > lo)
    }

    /// Whether the configured law is sampled or saturated.
    fn held_or_clamped(&self) -> bool {
        configured(&self.nominal.controller().describe()).is_ok_and(|c| c.period.is_some() || c.limit.is_some())
    }

    /// A box that is one point on a sampled or saturated loop: the loop certificate of the
    /// configured loop ([`LoopCertifier`]), as the single cell.
    fn point_certificate(&self) -> Result<RobustCertificate> {
        let c = self.nominal.certify()?;
        let refused = if !c.certified {
            Some(c.reason.clone().unwrap_or_else(|| "no loop certificate".into()))
        } else if !c.applies_to_configured_loop {
            Some(format!(
                "the loop certificate does not apply to the configured loop (violated: {})",
                c.violated.join(", ")
            ))
        } else if c.rate < self.required {
            Some(self.below_required(c.rate))
        } else {
            None
        };
        let nominal = self.nominal.arm().segments().first().map(|s| PlantPoint::from(s.params()));
        if let Some(reason) = refused {
            return Ok(RobustCertificate { assumes: c.assumes, ..self.refused(reason, nominal, 1) });
        }
        let cell = RobustCell {
            cell: BTreeMap::new(),
            center: c.center.clone(),
            p: c.p.clone(),
            rate: c.rate,
            gain: c.gain,
            v_inf: c.v_inf,
            region: c.region,
        };
        Ok(RobustCertificate {
            certified: true,
            reason: None,
            rate: c.rate,
            gain: c.gain,
            v_inf: c.v_inf,
            cells: vec![cell],
            worst_plant: nominal,
            cells_examined: 1,
            assumes: c.assumes,
        })
    }

    /// What every cell shares, or the refusal of the box before any plant is checked.
    fn prepared(&self) -> std::result::Result<Setup, Box<RobustCertificate>> {
        if let Some(reason) = self.structural_refusal() {
            return Err(Box::new(self.refused(reason, None, 0)));
        }
        let description = self.nominal.controller().describe();
        let c = configured(&description).map_err(|r| Box::new(self.refused(r.into_owned(), None, 0)))?;
        let center = match self.nominal.center(&c.law) {
            Ok(center) => center,
            Err(e) => {
                let reason = format!("no rest point of the nominal loop found near kappa_d ({e})");
                let worst = self.nominal.arm().segments().first().map(|s| PlantPoint::from(s.params()));
                return Err(Box::new(self.refused(reason, worst, 0)));
            }
        };
        let Some((bound, eta0)) = self.effective_bound(c.law.target) else {
            return Err(Box::new(self.refused(CANNOT_BOUND_OVER_LENGTHS.to_owned(), None, 0)));
        };
        Ok(self.setup(&c.law, center, bound, eta0))
    }

    /// The class and `η0` every plant of the box satisfies (see the
    /// [module docs](self#uncertain-lengths)); `None` when the length is uncertain and the
    /// h-model cannot bound itself over it.
    fn effective_bound(&self, target: &[f64]) -> Option<(crate::model::UncertaintyBound, f64)> {
        match self.uncertain_length() {
            Some(lengths) => {
                let (own, shift) = self.nominal.h().over_lengths(self.nominal.arm(), lengths, target)?;
                // An explicit bound replaces `own` here (and must cover it: `h_outside_bound`);
                // the shift of the value at the target is the plants' either way.
                let (bound, eta0) = self.nominal.uncertainty().effective(own);
                Some((bound, eta0 + self.nominal.uncertainty().scale() * shift))
            }
            None => Some(self.nominal.effective_bound()),
        }
    }

    fn setup(
        &self,
        law: &crate::control::LinearLaw<'_>,
        center: Vec<f64>,
        bound: crate::model::UncertaintyBound,
        eta0: f64,
    ) -> Setup {
        let n2 = center.len();
        let zeros = vec![0.0; n2];
        let tau_c: Vec<f64> = (0..n2).map(|k| law.torque(k, center[k], 0.0)).collect();
        let h_c = self.nominal.h().eval(self.nominal.arm(), &center, &zeros);
        let h_d = self.nominal.h().eval(self.nominal.arm(), law.target, &zeros);
        let shift = norm((0..n2).map(|k| center[k] - law.target[k]));
        let model_shift = norm((0..n2).map(|k| h_c[k] - h_d[k]));
        let boxes = self.segment_boxes();
        let gains = law.gains;
        let gain = |k: usize| gains.components(k / 2)[k % 2];
        let same = |k: usize, j: usize| boxes[k / 2] == boxes[j / 2] && gain(k) == gain(j);
        let distinct: Vec<usize> = (0..2 * boxes.len()).filter(|&k| !(0..k).any(|j| same(k, j))).collect();
        let group = (0..2 * boxes.len()).map(|k| distinct.iter().position(|&j| same(k, j)).unwrap_or(0)).collect();
        let uncertain = (0..5).filter(|&k| self.plants.intervals()[k].is_some_and(|[lo, hi]| hi > lo)).collect();
        Setup {
            gains: gains.clone(),
            bound,
            stacked: bound.stacked(),
            weights: Weights::new(&bound),
            center,
            tau_c,
            h_c,
            fixed_offset: eta0 + bound.eta1() * shift + model_shift,
            boxes,
            distinct,
            group,
            uncertain,
            root: root_box(&self.plants),
        }
    }

    fn branch_and_bound(&self, s: &Setup) -> RobustCertificate {
        let root = s.root;
        // Per-plant checks: the corners and the centre of the box.
        let mut probe = Probe { worst: None, upper: f64::INFINITY };
        for x in &first_plants(s) {
            if let Err(r) = probe.check(s, x) {
                return self.refused(r, probe.worst.map(|w| w.1), 0);
            }
            if probe.upper < self.required {
                return self.refused(self.below_required(probe.upper), probe.worst.map(|w| w.1), 0);
            }
        }
        let m = probe.worst.as_ref().map_or(s.weights.fixed(), |w| w.2);
        let mut done: Vec<(SegmentBox, CellCert)> = Vec::new();
        let mut todo = vec![root];
        let mut examined = 0;
        loop {
            while let Some(cell) = todo.pop() {
                examined += 1;
                let mid = midpoint(&cell);
                let start = match probe.check(s, &mid) {
                    Err(r) => return self.refused(r, probe.worst.map(|w| w.1), examined),
                    Ok(p) => p,
                };
                if probe.upper < self.required {
                    return self.refused(self.below_required(probe.upper), probe.worst.map(|w| w.1), examined);
                }
                match certify_cell(s, &cell, m, &start.0, start.1, self.tolerance) {
                    Some(c) => done.push((cell, c)),
                    None => {
                        if examined + todo.len() + 2 > self.max_cells {
                            let reason = format!("undecided after {examined} cells");
                            return self.refused(reason, probe.worst.map(|w| w.1), examined);
                        }
                        todo.extend(split(s, &cell));
                    }
                }
            }
            let Some(i) = (0..done.len()).min_by(|&a, &b| done[a].1.sigma.total_cmp(&done[b].1.sigma)) else { break };
            let lower = 2.0 * done[i].1.sigma;
            // With a required rate the question is "lower >= required", and every plant seen
            // so far reaches it (else refused above): while lower < required <= upper a
            // finer partition may still certify it, so the tolerance is no reason to stop.
            let finished = if self.required > 0.0 {
                lower >= self.required
            } else {
                lower >= (1.0 - self.tolerance) * probe.upper
            };
            if finished || s.uncertain.is_empty() {
                break;
            }
            if examined + 2 > self.max_cells {
                // Every cell verifies, but at a rate the search could not bring within the
                // tolerance of the per-plant minimum (or up to the required rate): undecided,
                // not a pass at a rate below what was asked of the search.
                let reason = format!("undecided after {examined} cells");
                return self.refused(reason, probe.worst.map(|w| w.1), examined);
            }
            let (cell, _) = done.swap_remove(i);
            todo.extend(split(s, &cell));
        }
        let sigma = done.iter().map(|c| c.1.sigma).fold(f64::INFINITY, f64::min);
        let beta = done.iter().map(|c| c.1.beta).fold(0.0, f64::max);
        let whole = offset_over(s, &root);
        let (gain, v_inf) = floor(beta, whole, sigma);
        let cells = done
            .iter()
            .map(|(cell, c)| {
                let (gain, v_inf) = floor(c.beta, c.offset, c.sigma);
                RobustCell {
                    cell: s.uncertain.iter().map(|&k| (PARAMETER_NAMES[k].to_owned(), cell[k])).collect(),
                    center: s.center.chunks_exact(2).map(|r| [r[0], r[1]]).collect(),
                    p: s.group.chunks_exact(2).map(|g| [c.p[g[0]], c.p[g[1]]]).collect(),
                    rate: 2.0 * c.sigma,
                    gain,
                    v_inf,
                    region: None,
                }
            })
            .collect();
        RobustCertificate {
            certified: true,
            reason: None,
            rate: 2.0 * sigma,
            gain,
            v_inf,
            cells,
            worst_plant: probe.worst.map(|w| w.1),
            cells_examined: examined,
            assumes: self.assumes(),
        }
    }
}

/// The assumption on the plant the robust certificate adds.
pub const PLANT_IN_BOX: &str = "every segment's parameters constant and inside the parameter box";

/// `gain` and `v_inf` from `β`, the offset and σ (the loop certificate's input-to-state step).
fn floor(beta: f64, offset: f64, sigma: f64) -> (f64, f64) {
    if offset == 0.0 {
        return (1.0, 0.0);
    }
    let r = beta.sqrt() * offset / sigma;
    (2.0, 2.0 * r * r)
}

fn norm(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|x| x * x).sum::<f64>().sqrt()
}

/// The whole box as one cell (0 where a parameter is exact: `segment_at` reads only the
/// uncertain ones).
fn root_box(plants: &ParameterBox) -> SegmentBox {
    std::array::from_fn(|k| plants.intervals()[k].unwrap_or([0.0; 2]))
}

/// The plants checked before any cell: the centre of the box, then its corners.
fn first_plants(s: &Setup) -> Vec<[f64; 5]> {
    let mut points = vec![midpoint(&s.root)];
    points.extend(corners(&s.root, &s.uncertain));
    points
}

/// The corners of `cell` over its parameters `uncertain` (the others at its midpoint).
fn corners(cell: &SegmentBox, uncertain: &[usize]) -> Vec<[f64; 5]> {
    (0..1usize << uncertain.len())
        .map(|mask| {
            let mut x = midpoint(cell);
            for (j, &k) in uncertain.iter().enumerate() {
                x[k] = cell[k][(mask >> j) & 1];
            }
            x
        })
        .collect()
}

/// The segments at the corners of `cell` (its exact parameters are intervals of one
/// value); a corner whose parameters do not validate is left out.
fn box_corners(cell: &SegmentBox) -> Vec<Segment> {
    let uncertain: Vec<usize> = (0..cell.len()).filter(|&k| cell[k][0] != cell[k][1]).collect();
    corners(cell, &uncertain).into_iter().filter_map(|x| Segment::new(params_from_array(x)).ok()).collect()
}

fn midpoint(cell: &SegmentBox) -> [f64; 5] {
    cell.map(|[lo, hi]| 0.5 * (lo + hi))
}

/// Segment `i`'s parameters at the uncertain values of `x`.
fn segment_at(s: &Setup, i: usize, x: &[f64; 5]) -> SegmentParams {
    let nominal = s.boxes[i].map(|iv| iv[0]);
    let mut v = nominal;
    for &k in &s.uncertain {
        v[k] = x[k];
    }
    params_from_array(v)
}

/// Segment `i`'s box restricted to the uncertain intervals of `cell`.
fn segment_cell(s: &Setup, i: usize, cell: &SegmentBox) -> SegmentBox {
    let mut b = s.boxes[i];
    for &k in &s.uncertain {
        b[k] = cell[k];
    }
    b
}

/// The per-plant checks made so far: the lowest rate (an upper bound on the robust rate)
/// and the plant that has it.
struct Probe {
    /// `(rate, plant, multiplier parameter)` of the worst plant.
    worst: Option<(f64, PlantPoint, f64)>,
    upper: f64,
}

impl Probe {
    /// The tight certificate of the plant at `x` (every segment at `x` in its uncertain
    /// parameters): its `P` per distinct component loop, or the refusal naming the plant.
    fn check(&mut self, s: &Setup, x: &[f64; 5]) -> std::result::Result<(Vec<Mat2>, f64), String> {
        let params: Vec<SegmentParams> = (0..s.boxes.len()).map(|i| segment_at(s, i, x)).collect();
        let segments: Result<Vec<Segment>> = params.iter().map(|p| Segment::new(*p)).collect();
        // The tight check of the class the cells verify (its multiplier and P start them).
        let certifier = segments.and_then(Arm::new).and_then(|arm| Certifier::with_gains(&arm, &s.gains, s.stacked));
        let cert = certifier.as_ref().map_err(Clone::clone).and_then(Certifier::tight);
        let cert = match cert {
            Ok(c) => c,
            Err(e) => {
                self.worst = Some((0.0, params[0].into(), s.weights.fixed()));
                return Err(format!("a plant in the box is invalid: {e}"));
            }
        };
        let limiting = cert.limiting_segment().unwrap_or(0);
        if !cert.certified {
            self.worst = Some((0.0, params[limiting].into(), s.weights.fixed()));
            let own = certifier.ok().and_then(|c| c.rebound(s.bound).tight().ok()).is_some_and(|c| c.certified);
            if own {
                return Err("a plant in the box certifies only by the exact per-component check; the robust \
                            certificate verifies the stacked class it implies; see worst_plant"
                    .to_owned());
            }
            let why = super::loop_cert::refusal_of(&cert);
            return Err(format!("a plant in the box is not certifiable ({why}); see worst_plant"));
        }
        if cert.rate < self.upper {
            self.upper = cert.rate;
            self.worst = Some((cert.rate, params[limiting].into(), s.weights.parameter(cert.multiplier)));
        }
        Ok((s.distinct.iter().map(|&k| *cert.component_matrix(k)).collect(), 0.5 * cert.rate))
    }
}

/// The polytope vertices `(a0, a1, b2)` enclosing the coefficients of a segment whose
/// parameters lie in `b` (see the [module docs](self#why-vertices-suffice)), grouped by `b2`.
fn vertices(b: &SegmentBox, k1: f64, k2: f64) -> Vec<(f64, Vec<(f64, f64)>)> {
    let [ip, damping, c, ei, l] = *b;
    let ei_star = [ei[0] / l[1] - 0.5 * l[1] * c[1], ei[1] / l[0] - 0.5 * l[0] * c[0]];
    let c_star = [l[0] * c[0] / ei[1], l[1] * c[1] / ei[0]];
    let g = [2.0 / l[1], 2.0 / l[0]];
    let mut groups: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    for &inv in &dedup([1.0 / ip[1], 1.0 / ip[0]]) {
        for &gv in &dedup(g) {
            let b2 = gv * inv;
            let mut verts = Vec::new();
            for &e in &dedup(ei_star) {
                for &cs in &dedup(c_star) {
                    for &bv in &dedup(damping) {
                        let v = ((e + k1 * cs) * inv, (bv + k2 * cs) * inv);
                        if !verts.contains(&v) {
                            verts.push(v);
                        }
                    }
                }
            }
            groups.push((b2, verts));
        }
    }
    groups
}

fn dedup(v: [f64; 2]) -> Vec<f64> {
    if v[0] == v[1] { vec![v[0]] } else { v.to_vec() }
}

/// The σ that `p` (at its own scale, unit multiplier) certifies at every vertex.
fn sigma_at(p: &Mat2, groups: &[(f64, Vec<(f64, f64)>)], w: &Weights, q: (f64, f64)) -> f64 {
    groups.iter().map(|(b2, v)| sigma_at_unit_multiplier(p, v, *b2, w.s, q)).fold(f64::INFINITY, f64::min)
}

/// The best multiple of the shape `p` for the vertices: `(σ, t·p)`.
fn best_scale(p: &Mat2, groups: &[(f64, Vec<(f64, f64)>)], w: &Weights, q: (f64, f64)) -> (f64, Mat2) {
    let (_, top) = sym2_eigenvalues(p);
    if !(top > 0.0 && top.is_finite()) {
        return (f64::NEG_INFINITY, *p);
    }
    let shape = p.map(|r| r.map(|v| v / top));
    if w.s == 0.0 || q.0.max(q.1) == 0.0 {
        return (sigma_at(&shape, groups, w, q), shape);
    }
    let b2 = groups.iter().map(|g| g.0).fold(0.0, f64::max);
    let pbb = (shape[0][1] * b2).powi(2) + (shape[1][1] * b2).powi(2);
    let t0 = w.s * (q.0.max(q.1) / pbb).sqrt();
    if !(t0 > 0.0 && t0.is_finite()) {
        return (f64::NEG_INFINITY, shape);
    }
    let at = |x: f64| shape.map(|r| r.map(|v| v * x.exp()));
    let f = |x: f64| sigma_at(&at(x), groups, w, q);
    let [(x1, f1), (x2, f2)] = golden_section(t0.ln() - 20.0, t0.ln() + 20.0, 48, |a, b| a > b, f);
    if f1 > f2 { (f1, at(x1)) } else { (f2, at(x2)) }
}

/// A verified certificate of `cell` with multiplier parameter `m`, starting from the
/// centre plant's matrices `start` and its tight σ `centre` (`None` when no `P` verifies a
/// positive rate).
fn certify_cell(s: &Setup, cell: &SegmentBox, m: f64, start: &[Mat2], centre: f64, tolerance: f64) -> Option<CellCert> {
    let w = &s.weights;
    let q = w.q(m);
    let mut ps = Vec::with_capacity(s.distinct.len());
    let mut sigma = f64::INFINITY;
    let mut beta = 0.0f64;
    for (g, &k) in s.distinct.iter().enumerate() {
        let groups = vertices(&segment_cell(s, k / 2, cell), s.gains.k1()[k], s.gains.k2()[k]);
        let (mut best, mut p) = best_scale(&start[g], &groups, w, q);
        // The centre plant's own rate bounds what any P can do here; search the shape only
        // when its matrix falls short of it.
        if !(best >= (1.0 - 0.5 * tolerance) * centre) {
            let mut cands = vec![start[g]];
            for (_, v) in &groups {
                for &(a0, a1) in v {
                    cands.extend(lyapunov_candidate(a0, a1, 0.0));
                }
            }
            let (_, shape) = optimise_shape(&cands, |p| best_scale(p, &groups, w, q).0);
            let (found, scaled) = best_scale(&shape, &groups, w, q);
            if found > best {
                (best, p) = (found, scaled);
            }
        }
        // The verification: the returned P at its own scale, every vertex.
        let verified = sigma_at(&p, &groups, w, q);
        if !(verified > 0.0 && best.is_finite()) {
            return None;
        }
        sigma = sigma.min(verified);
        let b2max = groups.iter().map(|g| g.0).fold(0.0, f64::max);
        beta = beta.max(b2max * b2max * p[1][1]);
        ps.push(p);
    }
    Some(CellCert { p: ps, sigma, beta, offset: offset_over(s, cell) })
}

/// `offset_C` over every plant whose segments lie in `cell` (see the
/// [module docs](self#equilibria-and-offsets)).
fn offset_over(s: &Setup, cell: &SegmentBox) -> f64 {
    let mut sum = 0.0;
    for i in 0..s.boxes.len() {
        let [_, _, c, ei, l] = segment_cell(s, i, cell);
        let g1 = [l[0] * l[0] * c[0] / (2.0 * ei[1]), l[1] * l[1] * c[1] / (2.0 * ei[0])];
        let g2 = [ei[0] / 2.0 - l[1] * l[1] * c[1] / 4.0, ei[1] / 2.0 - l[0] * l[0] * c[0] / 4.0];
        for k in 2 * i..2 * i + 2 {
            let mut worst = 0.0f64;
            for a in g1 {
                for b in g2 {
                    worst = worst.max((a * s.tau_c[k] + s.h_c[k] - b * s.center[k]).abs());
                }
            }
            sum += worst * worst;
        }
    }
    s.fixed_offset + sum.sqrt()
}

/// `cell` halved along its relatively widest uncertain interval.
fn split(s: &Setup, cell: &SegmentBox) -> [SegmentBox; 2] {
    let rel = |k: usize| {
        let [lo, hi] = cell[k];
        (hi - lo) / (0.5 * (lo.abs() + hi.abs())).max(f64::MIN_POSITIVE)
    };
    let k = s.uncertain.iter().copied().max_by(|&a, &b| rel(a).total_cmp(&rel(b))).unwrap_or(0);
    let mid = 0.5 * (cell[k][0] + cell[k][1]);
    let (mut a, mut b) = (*cell, *cell);
    a[k][1] = mid;
    b[k][0] = mid;
    [a, b]
}
