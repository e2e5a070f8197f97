//! The pointwise residual of the fitted model and the bound [`Eta`] on it (module docs of
//! [`identify`](super), "The uncertainty bound").

use nalgebra::{Matrix3, Vector3};

use super::quantile::normal_quantile;
use super::{Eta, Record, WindowWeights};
use crate::model::UncertaintyClass;

/// `∫₀¹ g du` of [`residual_kernel`]: `B(7, 7)·(1 − (68/3)/60) = (1/12012)·(28/45)`.
const KERNEL_INTEGRAL: f64 = 1.0 / 19305.0;

/// The residual kernel `g(u) = φ(u)·(1 − (68/3)s²)` with `φ = u⁶(1 − u)⁶`, `s = u − ½`,
/// and its first two derivatives in `u`.
///
/// - The factor makes the second moment vanish (`∫s²φ/∫φ = 1/60` and `∫s⁴φ/∫φ = 1/1360`,
///   the Beta(7, 7) moments), so `g` is a fourth-order kernel: smoothing with it
///   reproduces cubics in time, and its first error term is `O(W⁴)`.
/// - `u⁶` (not the estimator's `u⁴`) makes `g̈` vanish to fourth order at the window ends,
///   so the trapezoidal sums converge as `O(Δt⁶)` (Euler–Maclaurin): on exact data the
///   residual is at rounding level where `u⁴` leaves an `O(Δt⁴)` term that a short
///   window magnifies as `W⁻⁶`.
fn residual_kernel(u: f64) -> [f64; 3] {
    let (w, dw) = (u * (1.0 - u), 1.0 - 2.0 * u);
    let (w4, s) = (w * w * w * w, u - 0.5);
    let (phi, dphi, ddphi) = (w4 * w * w, 6.0 * w4 * w * dw, 6.0 * w4 * (5.0 * dw * dw - 2.0 * w));
    let (q, dq, ddq) = (1.0 - 68.0 / 3.0 * s * s, -136.0 / 3.0 * s, -136.0 / 3.0);
    [phi * q, dphi * q + phi * dq, ddphi * q + 2.0 * dphi * dq + phi * ddq]
}

/// What the bound needs of one segment's fit.
pub(super) struct SegmentModel {
    /// The estimate `(p1, p2, p3)`.
    pub(super) p: [f64; 3],
    /// The box's half-widths.
    pub(super) half: [f64; 3],
    /// `l·I_p/2` (1 without [`Known`](super::Known) values): acceleration to `h` units.
    pub(super) to_h: f64,
}

/// The noise standard deviation of a sampled signal from its fourth differences: for
/// white noise of variance `σ²`, `Δ⁴` has variance `70σ²` (`1 + 16 + 36 + 16 + 1`), while
/// a smooth signal contributes only `Δt⁴·κ⁗`.
fn noise_level(x: &[f64]) -> f64 {
    if x.len() < 5 {
        return 0.0;
    }
    let sum: f64 = x.windows(5).map(|w| (w[0] - 4.0 * w[1] + 6.0 * w[2] - 4.0 * w[3] + w[4]).powi(2)).sum();
    (sum / (70.0 * (x.len() - 4) as f64)).sqrt()
}

/// One constraint of the envelope: at a sample, `|e|`, `|ė|` and the residual to cover.
struct Sample {
    e: f64,
    de: f64,
    need: f64,
}

/// [`Eta`] for the fits `models` of `record`, from the residual at every sample whose
/// `half`-sample neighbourhood lies in the run (module docs).
pub(super) fn pointwise_bound(
    record: &Record,
    models: &[SegmentModel],
    half: usize,
    confidence: f64,
    units: &'static str,
) -> Eta {
    let n = record.len();
    let centres = half..n - half;
    let total = 2 * models.len() * centres.len();
    // Each sample's residual carries the differentiator's noise; the allowance covers it
    // at every sample at once with probability `confidence` (Bonferroni, normal noise).
    let z = normal_quantile(1.0 - (1.0 - confidence) / (2.0 * total as f64));
    let mut samples = Vec::with_capacity(total);
    let mut centre = Vec::with_capacity(2 * models.len());
    let mut noise_floor = 0.0_f64;
    for (j, model) in models.iter().flat_map(|m| [m, m]).enumerate() {
        let kappa = record.column(0, j);
        let mean = kappa.iter().sum::<f64>() / n as f64;
        centre.push(mean);
        let [p1, p2, p3] = model.p;
        // The residual's noise: `σ_κ` times the norm of its weights on the curvature
        // samples (those of the first window; the grid is uniform to the estimator's
        // assumption).
        let t = record.times();
        let mut weights = WindowWeights::new(t, 0, 2 * half, residual_kernel);
        let norm = 1.0 / ((t[2 * half] - t[0]) * KERNEL_INTEGRAL);
        let gain = (0..weights.w.len())
            .map(|k| (norm * (weights.ddw[k] - p2 * weights.dw[k] + p3 * weights.w[k])).powi(2))
            .sum::<f64>()
            .sqrt();
        let allowance = z * noise_level(kappa) * gain;
        noise_floor = noise_floor.max(allowance * model.to_h);
        for c in centres.clone() {
            let (start, end) = (c - half, c + half);
            if !weights.fits(t, start) {
                weights = WindowWeights::new(t, start, end, residual_kernel);
            }
            let norm = 1.0 / ((t[end] - t[start]) * KERNEL_INTEGRAL);
            let [tau, dg_kappa, g_kappa, ddg_kappa] = weights.integrals(record, j, start);
            let x = [tau * norm, dg_kappa * norm, -g_kappa * norm];
            let residual = ddg_kappa * norm - p1 * x[0] - p2 * x[1] - p3 * x[2];
            // The largest |residual| over the box: it is linear in (p1, p2, p3).
            let over_box: f64 = (0..3).map(|i| model.half[i] * x[i].abs()).sum();
            samples.push(Sample {
                e: (g_kappa * norm - mean).abs(),
                de: (dg_kappa * norm).abs(),
                need: model.to_h * (residual.abs() + over_box + allowance),
            });
        }
    }
    let [eta0, eta1, eta2] = envelope(&samples);
    Eta {
        class: UncertaintyClass::ComponentSum,
        eta0,
        eta1,
        eta2,
        units,
        centre,
        e_max: samples.iter().map(|s| s.e).fold(0.0, f64::max),
        de_max: samples.iter().map(|s| s.de).fold(0.0, f64::max),
        noise_floor,
        residual_window: record.times()[2 * half] - record.times()[0],
        covers: super::COVERS,
    }
}

/// The `(η0, η1, η2) ≥ 0` with `η0 + η1·e + η2·ė ≥ need` at every sample that minimise the
/// bound's mean over the samples, `η0 + η1·mean e + η2·mean ė`: the LP's dual,
/// `max Σ need_k y_k` subject to `Σ y_k (1, e_k/ē, ė_k/ē̇) ≤ (1, 1, 1)`, `y ≥ 0`, has three
/// rows, so a revised simplex over the samples as columns solves it exactly; its
/// multipliers are the (scaled) `η`. A last pass raises `η0` to the largest shortfall,
/// so the result covers every sample whatever the rounding.
fn envelope(samples: &[Sample]) -> [f64; 3] {
    let mean = |f: fn(&Sample) -> f64| samples.iter().map(f).sum::<f64>() / samples.len().max(1) as f64;
    let scale = [1.0, mean(|s| s.e), mean(|s| s.de)];
    let unit = |v: f64, m: f64| if m > 0.0 { v / m } else { 0.0 };
    // Variable `v`: `v < 3` the slack of row `v`, else the sample `v − 3`.
    let column = |v: usize| -> Vector3<f64> {
        match v.checked_sub(3) {
            None => Vector3::ith(v, 1.0),
            Some(k) => Vector3::new(1.0, unit(samples[k].e, scale[1]), unit(samples[k].de, scale[2])),
        }
    };
    let cost = |v: usize| v.checked_sub(3).map_or(0.0, |k| samples[k].need);
    let columns: Vec<Vector3<f64>> = (3..samples.len() + 3).map(column).collect();
    let tolerance = 1e-12 * samples.iter().map(|s| s.need).fold(0.0, f64::max);
    let mut basis = [0, 1, 2];
    let mut eta = Vector3::zeros();
    // Dantzig's rule (the largest reduced cost), and Bland's (the first) after a
    // degenerate step, which rules out cycling.
    let mut bland = false;
    for _ in 0..1000 {
        let Some(inverse) = Matrix3::from_columns(&basis.map(column)).try_inverse() else { break };
        eta = inverse.transpose() * Vector3::from(basis.map(cost));
        let reduced = |v: usize| cost(v) - eta.dot(&if v < 3 { column(v) } else { columns[v - 3] });
        let mut entering = None;
        let mut best = tolerance;
        for v in 0..samples.len() + 3 {
            let r = reduced(v);
            if r > best && !basis.contains(&v) {
                (best, entering) = (r, Some(v));
                if bland {
                    break;
                }
            }
        }
        let Some(entering) = entering else { break };
        let (x, d) = (inverse * Vector3::new(1.0, 1.0, 1.0), inverse * column(entering));
        let ratio = |i: usize| x[i].max(0.0) / d[i];
        let leaving = (0..3)
            .filter(|&i| d[i] > 1e-12)
            .min_by(|&i, &l| ratio(i).total_cmp(&ratio(l)).then(basis[i].cmp(&basis[l])));
        let Some(leaving) = leaving else { break };
        bland = ratio(leaving) <= 1e-15;
        basis[leaving] = entering;
    }
    let unscale = |v: f64, m: f64| if m > 0.0 { v.max(0.0) / m } else { 0.0 };
    let (eta1, eta2) = (unscale(eta[1], scale[1]), unscale(eta[2], scale[2]));
    let eta0 = samples.iter().map(|s| s.need - eta1 * s.e - eta2 * s.de).fold(eta[0].max(0.0), f64::max);
    [eta0, eta1, eta2]
}

#[cfg(test)]
mod tests {
    use super::{KERNEL_INTEGRAL, Sample, envelope, residual_kernel};
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};

    /// Midpoint sums of `∫ s^k g du`.
    fn moment(k: i32) -> f64 {
        let n = 20_000;
        (0..n).map(|i| (i as f64 + 0.5) / n as f64).map(|u| (u - 0.5).powi(k) * residual_kernel(u)[0]).sum::<f64>()
            / n as f64
    }

    #[test]
    fn residual_kernel_integrates_to_its_constant_and_reproduces_cubics() {
        assert!((moment(0) - KERNEL_INTEGRAL).abs() < 1e-12);
        for k in 1..=3 {
            assert!(moment(k).abs() < 1e-12 * KERNEL_INTEGRAL, "moment {k}: {}", moment(k));
        }
        assert!(moment(4).abs() > 1e-5 * KERNEL_INTEGRAL);
    }

    #[test]
    fn residual_kernel_derivatives_match_finite_differences() {
        let h = 1e-5;
        for u in [0.1, 0.37, 0.5, 0.82] {
            let [_, d0, dd0] = residual_kernel(u);
            let ([p, dp, _], [m, dm, _]) = (residual_kernel(u + h), residual_kernel(u - h));
            assert!(((p - m) / (2.0 * h) - d0).abs() < 1e-8);
            assert!(((dp - dm) / (2.0 * h) - dd0).abs() < 1e-6);
        }
    }

    #[test]
    fn envelope_finds_the_exact_linear_bound_the_samples_lie_on() {
        // need = 0.1 + 2e + 0.5ė on a grid: the bound through every point is the optimum.
        let samples: Vec<Sample> = (0..=20)
            .flat_map(|i| (0..=10).map(move |k| (0.05 * i as f64, 0.3 * k as f64)))
            .map(|(e, de)| Sample { e, de, need: 0.1 + 2.0 * e + 0.5 * de })
            .collect();
        let [a, b, c] = envelope(&samples);
        assert!((a - 0.1).abs() < 1e-12 && (b - 2.0).abs() < 1e-12 && (c - 0.5).abs() < 1e-12, "{a} {b} {c}");
    }

    #[test]
    fn envelope_covers_every_sample_and_is_no_worse_on_average_than_a_constant() {
        let samples: Vec<Sample> = (0..200)
            .map(|k| {
                let (e, de) = ((k as f64 * 0.37).sin().abs(), (k as f64 * 0.11).cos().abs());
                Sample { e, de, need: 0.3 * e * e + 0.2 * de + 0.05 * (k as f64).sin() }
            })
            .collect();
        let [a, b, c] = envelope(&samples);
        assert!(a >= 0.0 && b >= 0.0 && c >= 0.0);
        let bound = |s: &Sample| a + b * s.e + c * s.de;
        assert!(samples.iter().all(|s| bound(s) >= s.need - 1e-12));
        let mean_bound = samples.iter().map(bound).sum::<f64>() / samples.len() as f64;
        let constant = samples.iter().map(|s| s.need).fold(0.0, f64::max);
        assert!(mean_bound <= constant + 1e-12, "{mean_bound} vs {constant}");
    }

    /// The LP's optimum by brute force: every vertex where three of the planes
    /// `η0 + η1 e_k + η2 ė_k = need_k` and `η_i = 0` meet, kept when feasible.
    fn brute_force_mean(samples: &[Sample]) -> f64 {
        let planes: Vec<([f64; 3], f64)> = samples
            .iter()
            .map(|s| ([1.0, s.e, s.de], s.need))
            .chain((0..3).map(|i| (std::array::from_fn(|c| if c == i { 1.0 } else { 0.0 }), 0.0)))
            .collect();
        let n = samples.len() as f64;
        let weights =
            [1.0, samples.iter().map(|s| s.e).sum::<f64>() / n, samples.iter().map(|s| s.de).sum::<f64>() / n];
        let mut best = f64::INFINITY;
        for a in 0..planes.len() {
            for b in a + 1..planes.len() {
                for c in b + 1..planes.len() {
                    let m = Matrix3::from_fn(|r, k| [planes[a].0, planes[b].0, planes[c].0][r][k]);
                    let Some(inverse) = m.try_inverse() else { continue };
                    let eta = inverse * Vector3::new(planes[a].1, planes[b].1, planes[c].1);
                    let feasible = eta.iter().all(|&v| v >= -1e-12)
                        && samples.iter().all(|s| eta[0] + eta[1] * s.e + eta[2] * s.de >= s.need - 1e-9);
                    if feasible {
                        best = best.min((0..3).map(|i| weights[i] * eta[i]).sum());
                    }
                }
            }
        }
        best
    }

    #[test]
    fn envelope_reaches_the_optimum_of_brute_force_vertex_enumeration() {
        for seed in 0..20 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let samples: Vec<Sample> = (0..25)
                .map(|_| {
                    let (e, de): (f64, f64) = (rng.random_range(0.0..1.0), rng.random_range(0.0..3.0));
                    let need = match seed % 3 {
                        0 => rng.random_range(0.0..1.0),
                        1 => 0.2 + e * e + rng.random_range(0.0..0.1),
                        _ => 0.5 * de + rng.random_range(0.0..0.3),
                    };
                    Sample { e, de, need }
                })
                .collect();
            let [a, b, c] = envelope(&samples);
            assert!(samples.iter().all(|s| a + b * s.e + c * s.de >= s.need - 1e-12), "seed {seed}");
            let n = samples.len() as f64;
            let mean = a
                + b * samples.iter().map(|s| s.e).sum::<f64>() / n
                + c * samples.iter().map(|s| s.de).sum::<f64>() / n;
            let optimum = brute_force_mean(&samples);
            assert!((mean - optimum).abs() <= 1e-9 * optimum.max(1.0), "seed {seed}: {mean} vs {optimum}");
        }
    }
}
