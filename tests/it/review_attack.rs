//! An independent falsifier of the sampled-data certificate, from a previous review: random
//! plants (negative `EI*` and damping included), extreme gains, every class, random periods
//! and disturbance bounds, simulated by its own RK4 of the held loop with six adversaries
//! (the pointwise `V̇`-maximising `w`, a random admissible one, the opposite sign, a constant
//! offset, and two that push the state the nominal hold will reach at the next sample), and
//! periods just below the independent stability limit. Every certified case must keep
//! `V ≤ gain·e^(−rate t)·V(0) + v_inf` at every RK4 step and `rate ≤ −2 ln ρ(Φ_T)/T`.
//!
//! CI runs a third of the cases; `FLEXARM_PROPTEST_CASES ≥ 1000` runs them all.

// `!(a <= b)` on purpose: a NaN is a failure.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
use crate::common::{held_loop_phi, spectral_radius};
use flexarm::prelude::*;
use flexarm::stability::{PlantCoefficients, SampledVerdict, certify_sampled};

struct Rng(u64);
impl Rng {
    fn u(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn lu(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.u()).exp()
    }
}

/// Simulate the sampled loop. state: per segment per component (e, ė). Adversary mode:
/// 0 = greedy V̇ (w ∝ BᵀSx stacked, full magnitude, plus d̄ in the same direction),
/// 1 = random admissible (fixed random direction per period, random fraction),
/// 2 = greedy with sign flipped (pushes V up against..) i.e. anti, 3 = constant offset d only + greedy Δh.
#[allow(clippy::too_many_arguments)]
fn simulate(
    pl: &[PlantCoefficients],
    k1: f64,
    k2: f64,
    bound: &UncertaintyBound,
    dbar: f64,
    t: f64,
    p: &[[[f64; 2]; 2]],
    x0: &[[f64; 2]],
    mode: usize,
    rng: &mut Rng,
    periods: usize,
    sub: usize,
) -> (f64, Vec<(f64, f64)>) {
    let n = x0.len();
    let vfun = |x: &[[f64; 2]]| -> f64 {
        x.iter()
            .enumerate()
            .map(|(j, v)| {
                let s = &p[j / 2];
                s[0][0] * v[0] * v[0] + 2.0 * s[0][1] * v[0] * v[1] + s[1][1] * v[1] * v[1]
            })
            .sum()
    };
    let v0 = vfun(x0);
    let mut x: Vec<[f64; 2]> = x0.to_vec();
    let mut out = Vec::new();
    let h = t / sub as f64;
    let comp = bound.class().is_componentwise();
    let mut dir: Vec<f64> = (0..n).map(|_| rng.u() * 2.0 - 1.0).collect();
    let mut frac = 1.0;
    for k in 0..periods {
        let u: Vec<f64> = x.iter().map(|v| -(k1 * v[0] + k2 * v[1])).collect();
        if mode == 1 {
            dir = (0..n).map(|_| rng.u() * 2.0 - 1.0).collect();
            frac = rng.u();
        }
        let dfix: Vec<f64> = (0..n).map(|j| if j == 0 { dbar } else { 0.0 }).collect();
        let xk = x.clone();
        let tk = k as f64 * t;
        let rhs = |x: &[[f64; 2]], tau: f64| -> Vec<[f64; 2]> {
            // w
            let bw: Vec<f64> = (0..n).map(|j| 2.0 / (pl[j / 2].length * pl[j / 2].inertia_density)).collect();
            let g: Vec<f64> = (0..n)
                .map(|j| {
                    let s = &p[j / 2];
                    bw[j] * (s[0][1] * x[j][0] + s[1][1] * x[j][1])
                })
                .collect();
            let mut w = vec![0.0; n];
            let g: Vec<f64> = if mode >= 4 {
                let sleft = (t - (tau - tk)).max(0.0);
                (0..n)
                    .map(|j| {
                        let c = &pl[j / 2];
                        let ip = c.inertia_density;
                        let bu = c.input_gain / ip;
                        let mut f = nalgebra::Matrix4::<f64>::zeros();
                        f[(0, 1)] = 1.0;
                        f[(1, 0)] = -c.effective_stiffness / ip;
                        f[(1, 1)] = -c.damping / ip;
                        f[(1, 2)] = -bu * k1;
                        f[(1, 3)] = -bu * k2;
                        let e = (f * sleft).exp();
                        let xi = nalgebra::Vector4::new(x[j][0], x[j][1], xk[j][0], xk[j][1]);
                        let y4 = e * xi;
                        let y = nalgebra::Vector2::new(y4[0], y4[1]);
                        let sm = nalgebra::Matrix2::new(p[j / 2][0][0], p[j / 2][0][1], p[j / 2][1][0], p[j / 2][1][1]);
                        let e11 = e.fixed_view::<2, 2>(0, 0).into_owned();
                        let gr = e11.transpose() * sm * y;
                        bw[j] * gr[1]
                    })
                    .collect()
            } else {
                g
            };
            let gd: Vec<f64> = if mode == 1 { dir.clone() } else { g.clone() };
            let sgn = if mode == 2 { -1.0 } else { 1.0 };
            if comp {
                for j in 0..n {
                    let m = bound.component_max_magnitude(x[j][0], x[j][1]) * if mode == 1 { frac } else { 1.0 };
                    w[j] = sgn * m * gd[j].signum();
                }
            } else {
                let en = x.iter().map(|v| v[0] * v[0]).sum::<f64>().sqrt();
                let den = x.iter().map(|v| v[1] * v[1]).sum::<f64>().sqrt();
                let m = bound.max_magnitude(en, den) * if mode == 1 { frac } else { 1.0 };
                let gn = gd.iter().map(|v| v * v).sum::<f64>().sqrt();
                if gn > 0.0 {
                    for j in 0..n {
                        w[j] = sgn * m * gd[j] / gn;
                    }
                }
            }
            // disturbance
            if dbar > 0.0 {
                if mode == 3 || mode == 5 {
                    for j in 0..n {
                        w[j] += dfix[j];
                    }
                } else {
                    let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if gn > 0.0 {
                        for j in 0..n {
                            w[j] += dbar * g[j] / gn;
                        }
                    }
                }
            }
            (0..n)
                .map(|j| {
                    let c = &pl[j / 2];
                    [
                        x[j][1],
                        (c.input_gain * u[j] - c.damping * x[j][1] - c.effective_stiffness * x[j][0]
                            + 2.0 / c.length * w[j])
                            / c.inertia_density,
                    ]
                })
                .collect()
        };
        for s in 0..sub {
            let add = |a: &[[f64; 2]], b: &[[f64; 2]], f: f64| -> Vec<[f64; 2]> {
                a.iter().zip(b).map(|(p, q)| [p[0] + f * q[0], p[1] + f * q[1]]).collect()
            };
            let t0 = tk + s as f64 * h;
            let a = rhs(&x, t0);
            let b = rhs(&add(&x, &a, 0.5 * h), t0 + 0.5 * h);
            let c = rhs(&add(&x, &b, 0.5 * h), t0 + 0.5 * h);
            let d = rhs(&add(&x, &c, h), t0 + h);
            for j in 0..n {
                for i in 0..2 {
                    x[j][i] += h / 6.0 * (a[j][i] + 2.0 * b[j][i] + 2.0 * c[j][i] + d[j][i]);
                }
            }
            out.push(((k * sub + s + 1) as f64 * h, vfun(&x)));
        }
    }
    (v0, out)
}

/// `n` cases for a full run, a third in CI.
fn scaled(n: usize) -> usize {
    let full =
        std::env::var("FLEXARM_PROPTEST_CASES").ok().and_then(|v| v.parse::<usize>().ok()).is_some_and(|c| c >= 1000);
    if full { n } else { n.div_ceil(3) }
}

fn attack(seed: u64, ncases: usize, extreme: bool) {
    let ncases = scaled(ncases);
    let mut rng = Rng(seed);
    let (mut certified, mut tried, mut viol, mut ratev) = (0, 0, 0, 0);
    let mut worst = 0.0f64;
    for case in 0..ncases {
        let nseg = 1 + (rng.u() * 2.0) as usize;
        let pl: Vec<PlantCoefficients> = (0..nseg)
            .map(|_| PlantCoefficients {
                inertia_density: rng.lu(1e-3, 1.0),
                damping: rng.lu(1e-4, 1.0) * if rng.u() < 0.1 { -0.01 } else { 1.0 },
                effective_stiffness: rng.lu(1e-3, 10.0) * if rng.u() < 0.3 { -1.0 } else { 1.0 },
                input_gain: rng.lu(0.1, 10.0),
                length: rng.lu(0.05, 1.0),
            })
            .collect();
        let k1 = rng.lu(0.01, if extreme { 1e5 } else { 50.0 });
        let k2 = rng.lu(0.01, if extreme { 1e3 } else { 20.0 });
        let t = rng.lu(1e-4, 0.5);
        let cls = (rng.u() * 5.0) as usize;
        let (e1, e2) = (rng.lu(1e-3, 10.0), rng.lu(1e-3, 10.0));
        let bound = match cls {
            0 => UncertaintyBound::zero(),
            1 => UncertaintyBound::both(e1, e2).unwrap(),
            2 => UncertaintyBound::sum(e1 * 0.1, e2 * 0.1).unwrap(),
            3 => UncertaintyBound::component_both(e1, e2).unwrap(),
            _ => UncertaintyBound::component_sum(e1 * 0.1, e2 * 0.1).unwrap(),
        };
        let dbar = if rng.u() < 0.4 { 0.0 } else { rng.lu(1e-4, 1.0) };
        tried += 1;
        let Ok(v) = certify_sampled(&pl, k1, k2, &bound, dbar, t) else { continue };
        // independent rho
        let rho = pl.iter().map(|c| spectral_radius(&held_loop_phi(c, k1, k2, t, 4000))).fold(0.0, f64::max);
        let c = match v {
            SampledVerdict::Certified(c) => c,
            SampledVerdict::Refused { reason, .. } => {
                assert!(!reason.is_empty());
                if rho < 0.999 && bound.is_zero() && dbar == 0.0 {
                    eprintln!("case {case}: nominal refused rho={rho}: {reason}");
                }
                continue;
            }
        };
        certified += 1;
        let limit = -2.0 * rho.ln() / t;
        if !(rho < 1.0) || c.rate > limit * (1.0 + 1e-7) + 1e-12 {
            ratev += 1;
            eprintln!(
                "RATE case {case}: rate {} limit {limit} rho {rho} cert rho {} pl {pl:?} k {k1} {k2} T {t}",
                c.rate, c.spectral_radius
            );
        }
        let p: Vec<[[f64; 2]; 2]> = c.p.iter().map(|pp| pp[0]).collect();
        let periods = ((8.0 / c.rate) / t).ceil().clamp(20.0, 400.0) as usize;
        for mode in 0..6 {
            for _ in 0..3 {
                let x0: Vec<[f64; 2]> =
                    (0..2 * nseg).map(|_| [rng.u() * 2.0 - 1.0, (rng.u() * 2.0 - 1.0) * rng.lu(0.1, 10.0)]).collect();
                let (v0, traj) = simulate(&pl, k1, k2, &bound, dbar, t, &p, &x0, mode, &mut rng, periods, 64);
                for (tt, vv) in traj {
                    let b = c.gain * (-c.rate * tt).exp() * v0 + c.v_inf;
                    let ex = vv / b;
                    if ex > worst {
                        worst = ex;
                    }
                    if !(vv <= b * (1.0 + 1e-7)) {
                        viol += 1;
                        eprintln!(
                            "VIOL case {case} mode {mode} t {tt} V {vv} bound {b} (ratio {ex}) V0 {v0} gain {} rate {} vinf {} pl {pl:?} k {k1} {k2} T {t} bound {bound:?} dbar {dbar} x0 {x0:?} P {p:?}",
                            c.gain, c.rate, c.v_inf
                        );
                        break;
                    }
                    if !vv.is_finite() {
                        break;
                    }
                }
            }
        }
    }
    eprintln!(
        "seed {seed}: tried {tried}, certified {certified}, rate-limit violations {ratev}, bound violations {viol}, worst V/bound {worst}"
    );
    assert!(viol == 0 && ratev == 0);
}

#[test]
fn sampled_random_a() {
    attack(0x1234_5678_9abc_def1, 60, false);
}
#[test]
fn sampled_random_b() {
    attack(0xdead_beef_0bad_f00d, 60, true);
}
#[test]
fn sampled_random_c() {
    attack(0x0f0f_1234_aaaa_5555, 80, false);
}

#[test]
fn sampled_near_instability_limit() {
    let mut rng = Rng(0x5151_7777_1212_3434);
    let (mut cert, mut tried, mut viol) = (0, 0, 0);
    let mut worst = 0.0f64;
    for case in 0..30 {
        let c = PlantCoefficients {
            inertia_density: rng.lu(1e-2, 1.0),
            damping: rng.lu(1e-3, 0.5),
            effective_stiffness: rng.lu(1e-2, 5.0) * if rng.u() < 0.3 { -1.0 } else { 1.0 },
            input_gain: rng.lu(0.3, 3.0),
            length: rng.lu(0.1, 1.0),
        };
        let pl = vec![c, c];
        let (k1, k2) = (rng.lu(1.0, 100.0), rng.lu(0.5, 20.0));
        // bisection on T for rho = 1 (from small T, assumed stable)
        let (mut lo, mut hi) = (1e-5, 2.0);
        if spectral_radius(&held_loop_phi(&c, k1, k2, lo, 4000)) >= 1.0 {
            continue;
        }
        for _ in 0..40 {
            let m = (lo * hi).sqrt();
            if spectral_radius(&held_loop_phi(&c, k1, k2, m, 4000)) < 1.0 { lo = m } else { hi = m }
        }
        let t = lo * [0.9, 0.99, 0.999][case % 3];
        let bound = match case % 5 {
            0 | 1 => UncertaintyBound::zero(),
            2 => UncertaintyBound::component_sum(0.01, 0.01).unwrap(),
            3 => UncertaintyBound::component_both(0.05, 0.05).unwrap(),
            _ => UncertaintyBound::sum(0.01, 0.001).unwrap(),
        };
        let dbar = if case % 2 == 0 { 0.0 } else { 1e-3 };
        tried += 1;
        let Ok(SampledVerdict::Certified(cc)) = certify_sampled(&pl, k1, k2, &bound, dbar, t) else { continue };
        cert += 1;
        let rho = spectral_radius(&held_loop_phi(&c, k1, k2, t, 4000));
        assert!(cc.rate <= -2.0 * rho.ln() / t * (1.0 + 1e-7), "rate {} limit {}", cc.rate, -2.0 * rho.ln() / t);
        let p: Vec<[[f64; 2]; 2]> = cc.p.iter().map(|pp| pp[0]).collect();
        let periods = ((6.0 / cc.rate) / t).ceil().clamp(20.0, 600.0) as usize;
        for mode in 0..6 {
            let x0: Vec<[f64; 2]> =
                (0..4).map(|_| [rng.u() * 2.0 - 1.0, (rng.u() * 2.0 - 1.0) * rng.lu(0.1, 10.0)]).collect();
            let (v0, traj) = simulate(&pl, k1, k2, &bound, dbar, t, &p, &x0, mode, &mut rng, periods, 32);
            for (tt, vv) in traj {
                let b = cc.gain * (-cc.rate * tt).exp() * v0 + cc.v_inf;
                worst = worst.max(vv / b);
                if !(vv <= b * (1.0 + 1e-7)) {
                    viol += 1;
                    eprintln!(
                        "VIOL near-limit case {case} mode {mode} t {tt} V {vv} b {b} c {c:?} k {k1} {k2} T {t} bound {bound:?} dbar {dbar} x0 {x0:?}"
                    );
                    break;
                }
            }
        }
    }
    eprintln!("near-limit: tried {tried} certified {cert} violations {viol} worst {worst}");
    assert_eq!(viol, 0);
}
#[test]
fn sampled_random_d_extreme() {
    attack(0x7777_0000_3333_9999, 80, true);
}
