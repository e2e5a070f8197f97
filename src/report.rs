//! The certify report: a scenario's gain checks as one document, the one the
//! `flexarm certify --json` command prints and the Python bindings return: the certificate
//! of the loop as configured (`loop`, [`LoopCertificate`]) and the three idealised checks.
//! Every check carries what it assumes, whether that applies to the configured loop, the
//! assumptions the loop breaks, and its margin (a number, or `"unbounded"`).
//!
//! Only sound, certified checks carry a rate and a Lyapunov matrix: a check that did not
//! certify reports `null` for both, so a reader cannot mistake a number for a guarantee.
//! The printed conditions (16)–(18) are reported with their `(α, β, γ)` and claimed rate
//! (34), and `sound: false`: as printed they hold for any gains (see [`crate::stability`]).

use serde::Serialize;

use crate::control::Gains;
use crate::model::UncertaintyBound;
use crate::stability::design::Design;
use crate::stability::rules::TuningRules;
use crate::stability::{Certificate, Certifier, Failure, LoopCertificate, RobustCertificate};

type Mat2 = [[f64; 2]; 2];

/// What every check reports about its scope (flattened into each check's object).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scope {
    /// What the check assumes about the loop.
    pub assumes: Vec<String>,
    /// `true` when the configured loop meets every assumption.
    pub applies_to_configured_loop: bool,
    /// The assumptions the configured loop breaks.
    pub violated: Vec<String>,
    /// `sup{s : the check certifies with s·(η0, η1, η2)}`; `"unbounded"` for `+∞`.
    #[serde(serialize_with = "crate::stability::margin_serde::serialize")]
    pub margin: f64,
}

impl Scope {
    fn of(c: &Certificate) -> Self {
        Scope {
            assumes: c.assumes.clone(),
            applies_to_configured_loop: c.applies_to_configured_loop,
            violated: c.violated.clone(),
            margin: c.margin,
        }
    }
}

/// The loop certificate as reported: numbers only when certified (see
/// [`LoopCertificate`] for their meaning).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopReport {
    /// `true` when the claim is proven for the configured loop.
    pub certified: bool,
    /// Why not, when not certified.
    pub reason: Option<String>,
    /// `[θ, q]` per segment, when a rest point was found.
    pub center: Option<Vec<[f64; 2]>>,
    /// Per segment `[P_θ, P_q]` (unnormalised), when certified.
    pub p: Option<Vec<[Mat2; 2]>>,
    /// The V-rate, when certified.
    pub rate: Option<f64>,
    /// The gain on `V(0)`, when certified.
    pub gain: Option<f64>,
    /// The floor, when certified.
    pub v_inf: Option<f64>,
    /// `V(0) ≤ region` required; `null`: every initial state (or not certified).
    pub region: Option<f64>,
    /// Scope and margin.
    #[serde(flatten)]
    pub scope: Scope,
}

impl LoopReport {
    /// The report of `c`.
    pub fn of(c: &LoopCertificate) -> Self {
        let ok = c.certified;
        LoopReport {
            certified: ok,
            reason: c.reason.clone(),
            center: (!c.center.is_empty()).then(|| c.center.clone()),
            p: ok.then(|| c.p.clone()),
            rate: ok.then_some(c.rate),
            gain: ok.then_some(c.gain),
            v_inf: ok.then_some(c.v_inf),
            region: if ok { c.region } else { None },
            scope: Scope {
                assumes: c.assumes.clone(),
                applies_to_configured_loop: c.applies_to_configured_loop,
                violated: c.violated.clone(),
                margin: c.margin,
            },
        }
    }
}

/// The three checks of one plant/gain pair (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CertifyReport {
    /// The certificate of the loop as configured, when the report is of a configured loop.
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub loop_certificate: Option<LoopReport>,
    /// The certificate of the loop over the scenario's parameter box, when it has one
    /// ([`RobustCertificate`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustCertificate>,
    /// The paper's printed conditions (16)–(18).
    pub printed: PrintedReport,
    /// The corrected conditions ([theory §4](crate::theory#4-the-lyapunov-argument)).
    pub corrected: GuaranteeReport,
    /// The tight certificate ([theory §5](crate::theory#5-the-tight-certificate)).
    pub tight: GuaranteeReport,
    /// Proportional gain `k1` (`K1 = k1 I`, eq. 15); with per-segment gains the largest.
    pub k1: f64,
    /// Derivative gain `k2` (`K2 = k2 I`, eq. 15); with per-segment gains the largest.
    pub k2: f64,
    /// The gains certified, one `[θ, q]` row per segment (`{"k1": …, "k2": …}`).
    pub gains: Gains,
    /// The uncertainty bound on `Δh` (eqs. 8–9) the checks assume.
    pub bound: UncertaintyBound,
}

/// The printed conditions (16)–(18): whether some `(α, β, γ)` satisfies them. Never a
/// guarantee.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PrintedReport {
    /// `true` when `(α, β, γ)` satisfying (16)–(18) were found.
    pub holds: bool,
    /// `α` of eq. (19), when the search produced coefficients.
    pub alpha: Option<f64>,
    /// `β` of eq. (19).
    pub beta: Option<f64>,
    /// `γ` of eq. (19).
    pub gamma: Option<f64>,
    /// The rate eq. (34) claims, `m*/M*`, when the conditions hold.
    pub claimed_rate: Option<f64>,
    /// Always `false`: the printed conditions do not imply stability.
    pub sound: bool,
    /// Why the conditions were not evaluated, when they were not: a segment whose θ and q
    /// gains differ ((16)–(17) are stated for `k_θ = k_q`). Absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_evaluated: Option<String>,
    /// Scope and margin.
    #[serde(flatten)]
    pub scope: Scope,
}

/// A sound check (corrected or tight): its rate and Lyapunov matrix when it certifies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuaranteeReport {
    /// `true` when the check certifies `V(t) ≤ V(0) e^{−rate·t}` for every admissible `h`.
    pub certified: bool,
    /// The certified decay rate of `V`, `None` when not certified.
    pub rate: Option<f64>,
    /// The first segment's `P` (its θ component's when the components have their own)
    /// scaled to largest eigenvalue one ([`Certificate::normalized_lyapunov`]), `None` when
    /// not certified.
    pub p: Option<[[f64; 2]; 2]>,
    /// Why not, when not certified.
    pub failure: Option<Failure>,
    /// Every segment's `P` as `[P_θ, P_q]` (the same matrix for both components unless the
    /// segment's θ and q gains differ), scaled as `p`: the tight check only, when certified.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p_segments: Option<Vec<[Mat2; 2]>>,
    /// Scope and margin.
    #[serde(flatten)]
    pub scope: Scope,
}

impl GuaranteeReport {
    fn of(c: &Certificate, per_segment: bool) -> Self {
        let ok = c.is_guarantee();
        let p_segments = (per_segment && ok).then(|| c.normalized_lyapunov());
        GuaranteeReport {
            certified: ok,
            rate: ok.then_some(c.rate),
            p: if ok { c.normalized_lyapunov().first().map(|p| p[0]) } else { None },
            failure: c.failure.clone(),
            p_segments,
            scope: Scope::of(c),
        }
    }
}

impl CertifyReport {
    /// The report of `certifier`'s checks `[printed, corrected, tight]`, as
    /// [`Certifier::all`] returns them.
    pub fn new(certifier: &Certifier, [printed, corrected, tight]: &[Certificate; 3]) -> Self {
        let paper = printed.paper;
        CertifyReport {
            printed: PrintedReport {
                holds: printed.certified,
                alpha: paper.map(|p| p.alpha),
                beta: paper.map(|p| p.beta),
                gamma: paper.map(|p| p.gamma),
                claimed_rate: printed.certified.then_some(printed.rate),
                sound: printed.sound,
                not_evaluated: match &printed.failure {
                    Some(Failure::NotApplicable { reason }) => Some(reason.clone()),
                    _ => None,
                },
                scope: Scope::of(printed),
            },
            corrected: GuaranteeReport::of(corrected, false),
            tight: GuaranteeReport::of(tight, true),
            loop_certificate: None,
            robust: None,
            k1: certifier.k1(),
            k2: certifier.k2(),
            gains: certifier.gains(),
            bound: certifier.bound(),
        }
    }

    /// The same report with the loop certificate `c` (see [`LoopCertificate`]).
    pub fn with_loop(mut self, c: &LoopCertificate) -> Self {
        self.loop_certificate = Some(LoopReport::of(c));
        self
    }

    /// The same report with the robust certificate `c` over a parameter box.
    pub fn with_robust(mut self, c: &RobustCertificate) -> Self {
        self.robust = Some(c.clone());
        self
    }

    /// The report as pretty-printed JSON, keys sorted at every level (the
    /// `flexarm certify --json` output, without its final newline).
    #[cfg(feature = "scenario-files")]
    pub fn to_json(&self) -> String {
        // Through `Value`, whose maps are sorted: the key order does not depend on field
        // declaration order here or in nested types.
        serde_json::to_value(self).and_then(|v| serde_json::to_string_pretty(&v)).unwrap_or_default()
    }
}

/// The `flexarm design --json` document, which the Python bindings return too: the gains
/// as one `[θ, q]` row per segment, the certified robust V-rate, and the robust certificate
/// at those gains.
#[derive(Debug, Clone, Serialize)]
pub struct DesignReport<'a> {
    /// `k1` as `[θ, q]` per segment.
    pub k1: Vec<[f64; 2]>,
    /// `k2` as `[θ, q]` per segment.
    pub k2: Vec<[f64; 2]>,
    /// The certified robust V-rate.
    pub rate: f64,
    /// The robust certificate at the designed gains.
    pub certificate: &'a RobustCertificate,
    /// The tuning rules at the rate asked for, checked at the designed gains (they cover
    /// the continuous, unsaturated loop only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rules: Option<&'a TuningRules>,
}

impl<'a> DesignReport<'a> {
    /// The document of `design`.
    pub fn new(design: &'a Design) -> Self {
        DesignReport {
            k1: design.gains.k1_rows(),
            k2: design.gains.k2_rows(),
            rate: design.rate,
            certificate: &design.certificate,
            rules: design.rules.as_ref(),
        }
    }

    /// Pretty JSON with sorted keys, as `design --json` prints it.
    #[cfg(feature = "scenario-files")]
    pub fn to_json(&self) -> String {
        serde_json::to_value(self).and_then(|v| serde_json::to_string_pretty(&v)).unwrap_or_default()
    }
}
