//! A tiny exact linear program: maximise the smallest slack of homogeneous linear
//! inequalities in `x = (α, β, γ)`, by vertex enumeration.
//!
//! Every condition of Theorem 1 — printed (16)–(18) or corrected — is, for fixed gains
//! (and a fixed rate and Young weight ε), a homogeneous linear inequality `cᵀx > 0` in
//! `x = (α, β, γ)` ([theory §4](crate::theory#4-the-lyapunov-argument)). Homogeneity allows one normalisation; we take the simplex
//! `α + β + γ = 1`, `x ≥ 0` (compact, so the optimum exists and witnesses stay O(1)), and
//! solve
//!
//! ```text
//! maximise t  subject to  c_kᵀx ≥ t  (slack rows),  d_jᵀx ≥ 0  (plain rows),  x ∈ simplex.
//! ```
//!
//! Eliminating `γ = 1 − α − β` leaves three unknowns `(α, β, t)`. The feasible region is
//! pointed and `t` is bounded above on it, so the optimum sits at a vertex: the
//! intersection of three active constraints. Enumerating all triples of a working set of
//! rows (a few hundred 3×3 solves) is exact, simple to verify and fast enough; rows are added
//! to the working set while the working optimum violates one (constraint generation), so arms
//! with many distinct segments stay cheap. There is no pivoting rule to get wrong.

/// Relative feasibility tolerance of the vertex test.
const FEAS_TOL: f64 = 1e-11;

/// The optimum of [`max_min_slack`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LpOptimum {
    /// The maximiser `x = (α, β, γ)` on the simplex `α + β + γ = 1`.
    pub x: [f64; 3],
    /// The largest achievable smallest slack `t = min_k c_kᵀx`.
    pub t: f64,
}

/// Maximises `min_k c_kᵀx` over `x` in the simplex `{x ≥ 0, Σx = 1}` subject to
/// `d_jᵀx ≥ 0`; see the [module docs](self).
///
/// Returns `None` when `slack_rows` is empty, an entry is not finite, or the plain rows
/// leave nothing of the simplex.
pub fn max_min_slack(slack_rows: &[[f64; 3]], plain_rows: &[[f64; 3]]) -> Option<LpOptimum> {
    if slack_rows.is_empty() || slack_rows.iter().chain(plain_rows).flatten().any(|v| !v.is_finite()) {
        return None;
    }
    // Affine form g·(α, β, t) ≥ h of a homogeneous row c with γ = 1 − α − β.
    let affine = |c: &[f64; 3], w: f64| ([c[0] - c[2], c[1] - c[2], -w], -c[2]);
    let mut rows: Vec<([f64; 3], f64)> = Vec::with_capacity(slack_rows.len() + plain_rows.len() + 3);
    for e in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
        rows.push(affine(&e, 0.0));
    }
    rows.extend(plain_rows.iter().map(|c| affine(c, 0.0)));
    let first_slack = rows.len();
    rows.extend(slack_rows.iter().map(|c| affine(c, 1.0)));
    let scale: f64 = rows.iter().flat_map(|(g, h)| g.iter().chain(std::iter::once(h))).fold(0.0, |m, v| m.max(v.abs()));
    let scale = scale.max(f64::MIN_POSITIVE);
    let slack_of = |(g, h): &([f64; 3], f64), z: &[f64; 3]| {
        g[0] * z[0] + g[1] * z[1] + g[2] * z[2] - h + FEAS_TOL * scale * (1.0 + z[0].abs() + z[1].abs() + z[2].abs())
    };
    // Constraint generation: solve on a working set by vertex enumeration, add the most
    // violated row, repeat. Exact at termination (the relaxed optimum is feasible for all
    // rows), and the working set stays small even for arms with many distinct segments.
    let mut active: Vec<usize> = (0..first_slack).collect();
    // Small problems (one segment: about a dozen rows) are solved in one pass.
    active.extend(first_slack..rows.len().min(first_slack + 16));
    loop {
        let subset: Vec<([f64; 3], f64)> = active.iter().map(|&i| rows[i]).collect();
        let z = enumerate_vertices(&subset, &slack_of)?;
        let worst = (0..rows.len())
            .filter(|i| !active.contains(i))
            .map(|i| (i, slack_of(&rows[i], &z)))
            .filter(|(_, s)| *s < 0.0)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match worst {
            Some((i, _)) => active.push(i),
            None => {
                let (a, b) = (z[0].clamp(0.0, 1.0), z[1].clamp(0.0, 1.0));
                return Some(LpOptimum { x: [a, b, (1.0 - a - b).max(0.0)], t: z[2] });
            }
        }
    }
}

/// The feasible vertex of `rows` with the largest `t`: every triple of rows, intersected.
fn enumerate_vertices(
    rows: &[([f64; 3], f64)],
    slack_of: &impl Fn(&([f64; 3], f64), &[f64; 3]) -> f64,
) -> Option<[f64; 3]> {
    let n = rows.len();
    let mut best: Option<[f64; 3]> = None;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let Some(z) = solve3([rows[i].0, rows[j].0, rows[k].0], [rows[i].1, rows[j].1, rows[k].1]) else {
                    continue;
                };
                if best.is_none_or(|b| z[2] > b[2]) && rows.iter().all(|r| slack_of(r, &z) >= 0.0) {
                    best = Some(z);
                }
            }
        }
    }
    best
}

/// Solves the 3×3 system `G z = h` by Cramer's rule; `None` when (nearly) singular.
fn solve3(g: [[f64; 3]; 3], h: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&g);
    let norm = g.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(d.abs() > 1e-13 * norm.powi(3)) {
        return None;
    }
    let mut z = [0.0; 3];
    for c in 0..3 {
        let mut m = g;
        for r in 0..3 {
            m[r][c] = h[r];
        }
        z[c] = det(&m) / d;
    }
    z.iter().all(|v| v.is_finite()).then_some(z)
}
