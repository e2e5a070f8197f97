//! Theorem 1 exactly as printed: conditions (16)–(18), `δ1`, `δ2` of (29)–(30), `M*` of
//! (25) and the rate of (34).
//!
//! **These conditions certify nothing** (see the [module docs](super)): both (16) and (17)
//! have `−α` terms on their right-hand sides, so a large enough `α` satisfies them for any
//! plant and gains. They are kept for comparison with the paper; a [`Certificate`] from here
//! has `sound = false`.

use crate::model::UncertaintyBound;
use crate::stability::lp::max_min_slack;
use crate::stability::{Certificate, Certifier, Failure, Method, PaperParameters, SegmentLoop, Slack};

/// The printed quantities for one segment at `x = (α, β, γ)` (η's as printed, eqs. 8–9).
#[derive(Debug, Clone, Copy)]
struct Printed {
    s16: f64,
    s17: f64,
    s18a: f64,
    s18b: f64,
    delta1: f64,
    delta2: f64,
    m_star: f64,
}

fn printed(s: &SegmentLoop, eta1: f64, eta2: f64, x: [f64; 3]) -> Printed {
    let [alpha, beta, gamma] = x;
    let SegmentLoop { ip, b, ei, cs, l, k1, k2, .. } = *s;
    let cross = alpha - b * gamma - beta * ei;
    // (16): γc*K1 + ¼c*(K1β + K2γ) > γEI* − (2γ/l)η1 − ¼(α − bγ − βEI*)
    let lhs16 = gamma * cs * k1 + 0.25 * cs * (k1 * beta + k2 * gamma);
    let rhs16 = gamma * ei - 2.0 * gamma / l * eta1 - 0.25 * cross;
    // (17): βc*K2 + c*(K1β + K2γ) > βEI* − (2β/l)η2 − (α − bγ − βEI*)
    let lhs17 = beta * cs * k2 + cs * (k1 * beta + k2 * gamma);
    let rhs17 = beta * ei - 2.0 * beta / l * eta2 - cross;
    Printed {
        s16: lhs16 - rhs16,
        s17: lhs17 - rhs17,
        // (18): α > γI_p/2, β > 2γ
        s18a: alpha - 0.5 * gamma * ip,
        s18b: beta - 2.0 * gamma,
        // (29), (30) as printed
        delta1: lhs16 + gamma * ei - 2.0 * gamma / l * eta1 - 0.25 * cross,
        delta2: lhs17 + beta * ei - 2.0 * beta / l * eta2 - cross,
        // (25)
        m_star: (alpha + 0.5 * gamma * ip).max(ip * (beta + 2.0 * gamma)),
    }
}

/// Evaluates a homogeneous linear function at the unit vectors: its row in `(α, β, γ)`.
pub(crate) fn row(f: impl Fn([f64; 3]) -> f64) -> [f64; 3] {
    [f([1.0, 0.0, 0.0]), f([0.0, 1.0, 0.0]), f([0.0, 0.0, 1.0])]
}

impl Certifier {
    /// Conditions (16), (17), (18) and `δ1`, `δ2` of (29)–(30), `M*` of (25) at the given
    /// `(α, β, γ)` (`ε` is ignored: the printed proof fixes the split of (20)), for every
    /// distinct segment, with their slacks (LHS − RHS). `certified` means (16)–(18) hold;
    /// `rate` is what (34) claims, `m*/M*` with `m* = min(δ1, δ2)` (0 if `m* ≤ 0`).
    ///
    /// The result has `sound = false`: these conditions do not imply stability (see the
    /// [module docs](super) and [theory §4](crate::theory#4-the-lyapunov-argument)).
    ///
    /// Not evaluated (`certified = false`, [`Failure::NotApplicable`]) when a segment's θ
    /// and q gains differ: the paper states (16)–(17) for `k_θj = k_qj = k_j`.
    pub fn printed_at(&self, params: PaperParameters) -> Certificate {
        if let Some(refusal) = self.printed_refusal() {
            return refusal;
        }
        let x = [params.alpha, params.beta, params.gamma];
        let (eta1, eta2) = (self.bound.eta1(), self.bound.eta2());
        let mut cert = self.blank(Method::Printed);
        let (mut holds, mut m_star, mut big_m) = (true, f64::INFINITY, 0.0f64);
        let mut ps = Vec::new();
        for (i, s) in self.loops() {
            let p = printed(&s, eta1, eta2, x);
            for (name, v) in [
                ("(16)", p.s16),
                ("(17)", p.s17),
                ("(18a) alpha > gamma I_p/2", p.s18a),
                ("(18b) beta > 2 gamma", p.s18b),
            ] {
                holds &= v > 0.0;
                cert.slacks.push(Slack { name: format!("{name} seg {i}"), value: v });
            }
            cert.slacks.push(Slack { name: format!("delta1 (29) seg {i}"), value: p.delta1 });
            cert.slacks.push(Slack { name: format!("delta2 (30) seg {i}"), value: p.delta2 });
            m_star = m_star.min(p.delta1.min(p.delta2));
            big_m = big_m.max(p.m_star);
            ps.push(params.lyapunov_matrix(s.ip));
        }
        cert.certified = holds;
        cert.rate = if holds && m_star > 0.0 { m_star / big_m } else { 0.0 };
        cert.lyapunov = self.spread(&ps);
        cert.paper = Some(PaperParameters { epsilon: 0.25, ..params });
        if !holds {
            cert.failure = Some(Failure::ConditionsViolated);
        }
        cert
    }

    /// Decides whether **any** positive `(α, β, γ)` satisfies (16)–(18) as printed: a small
    /// LP (homogeneous, so normalised to the simplex and solved exactly by vertex
    /// enumeration, [`lp::max_min_slack`](super::lp::max_min_slack)) maximising the smallest
    /// slack. The witness is rescaled to `γ = 1` and evaluated with
    /// [`Certifier::printed_at`]. Because of the `−α` terms the answer is almost always
    /// "yes" — which is the point: `sound = false`.
    ///
    /// `margin` is the largest `s` at which (16)–(18) still hold for `(sη1, sη2)`, found by
    /// bracketing (factors of 2, up to `2^40`, beyond which it is `+∞`) and bisection.
    ///
    /// For gains whose θ and q components differ on some segment, the refusal of
    /// [`Certifier::printed_at`] with margin 0.
    pub fn printed(&self) -> Certificate {
        let mut cert = self.printed_search();
        if self.split_segment().is_some() {
            return cert;
        }
        cert.margin = self.printed_margin(cert.certified);
        cert
    }

    fn printed_margin(&self, holds_at_one: bool) -> f64 {
        let holds = |s: f64| {
            UncertaintyBound::new(self.bound.class(), s * self.bound.eta1(), s * self.bound.eta2())
                .is_ok_and(|b| self.rebound(b).printed_search().certified)
        };
        let (mut lo, mut hi) = if holds_at_one {
            let mut lo = 1.0;
            loop {
                if lo >= 2f64.powi(40) || self.bound.is_zero() {
                    return f64::INFINITY;
                }
                if !holds(2.0 * lo) {
                    break (lo, 2.0 * lo);
                }
                lo *= 2.0;
            }
        } else {
            if !holds(0.0) {
                return 0.0;
            }
            (0.0, 1.0)
        };
        for _ in 0..30 {
            let mid = 0.5 * (lo + hi);
            if holds(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    fn printed_search(&self) -> Certificate {
        if let Some(refusal) = self.printed_refusal() {
            return refusal;
        }
        let (eta1, eta2) = (self.bound.eta1(), self.bound.eta2());
        let mut rows = vec![[0.0, 0.0, 1.0]];
        for (_, s) in self.loops() {
            rows.push(row(|x| printed(&s, eta1, eta2, x).s16));
            rows.push(row(|x| printed(&s, eta1, eta2, x).s17));
            rows.push(row(|x| printed(&s, eta1, eta2, x).s18a));
            rows.push(row(|x| printed(&s, eta1, eta2, x).s18b));
        }
        match max_min_slack(&rows, &[]) {
            Some(opt) if opt.t > 0.0 && opt.x[2] > 0.0 => {
                let [a, b, g] = opt.x;
                match PaperParameters::new(a / g, b / g, 1.0) {
                    Ok(p) => self.printed_at(p),
                    Err(_) => self.printed_violated(),
                }
            }
            _ => self.printed_violated(),
        }
    }

    /// The refusal for gains the printed conditions do not express: a segment whose θ and
    /// q gains differ (the paper's (16)–(17) take `k_θj = k_qj = k_j`).
    fn printed_refusal(&self) -> Option<Certificate> {
        let i = self.split_segment()?;
        let mut cert = self.blank(Method::Printed);
        let g = self.gains();
        cert.failure = Some(Failure::NotApplicable {
            reason: format!(
                "segment {i} has different theta and q gains (k1 = {:?}, k2 = {:?}): the printed conditions \
                 (16)-(17) are stated for k_theta = k_q",
                g.k1_rows()[i],
                g.k2_rows()[i]
            ),
        });
        Some(cert)
    }

    fn printed_violated(&self) -> Certificate {
        let mut cert = self.blank(Method::Printed);
        cert.failure = Some(Failure::ConditionsViolated);
        cert
    }
}
