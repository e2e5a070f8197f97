//! The certify report: a scenario's three gain checks as one document, the one the
//! `flexarm certify --json` command prints and the Python bindings return.
//!
//! Only sound, certified checks carry a rate and a Lyapunov matrix: a check that did not
//! certify reports `null` for both, so a reader cannot mistake a number for a guarantee.
//! The printed conditions (16)–(18) are reported with their `(α, β, γ)` and claimed rate
//! (34), and `sound: false`: as printed they hold for any gains (see [`crate::stability`]).

use serde::Serialize;

use crate::model::UncertaintyBound;
use crate::stability::{Certificate, Certifier, Failure};

/// The three checks of one plant/gain pair (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CertifyReport {
    /// The paper's printed conditions (16)–(18).
    pub printed: PrintedReport,
    /// The corrected conditions ([theory §4](crate::theory#4-the-lyapunov-argument)).
    pub corrected: GuaranteeReport,
    /// The tight certificate ([theory §5](crate::theory#5-the-tight-certificate)).
    pub tight: GuaranteeReport,
    /// Proportional gain `k1` (`K1 = k1 I`, eq. 15).
    pub k1: f64,
    /// Derivative gain `k2` (`K2 = k2 I`, eq. 15).
    pub k2: f64,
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
}

/// A sound check (corrected or tight): its rate and Lyapunov matrix when it certifies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuaranteeReport {
    /// `true` when the check certifies `V(t) ≤ V(0) e^{−rate·t}` for every admissible `h`.
    pub certified: bool,
    /// The certified decay rate of `V`, `None` when not certified.
    pub rate: Option<f64>,
    /// The first segment's `P` scaled to largest eigenvalue one
    /// ([`Certificate::normalized_lyapunov`]), `None` when not certified.
    pub p: Option<[[f64; 2]; 2]>,
    /// Why not, when not certified.
    pub failure: Option<Failure>,
}

impl GuaranteeReport {
    fn of(c: &Certificate) -> Self {
        let ok = c.is_guarantee();
        GuaranteeReport {
            certified: ok,
            rate: ok.then_some(c.rate),
            p: if ok { c.normalized_lyapunov().first().copied() } else { None },
            failure: c.failure.clone(),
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
            },
            corrected: GuaranteeReport::of(corrected),
            tight: GuaranteeReport::of(tight),
            k1: certifier.k1(),
            k2: certifier.k2(),
            bound: certifier.bound(),
        }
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
