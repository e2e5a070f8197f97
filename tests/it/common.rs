//! Shared references for the integration tests: closed-form solutions and helpers.
#![allow(dead_code)]

use flexarm::integrate::OdeSystem;
use flexarm::prelude::*;
use std::path::PathBuf;

/// The tests' scratch directory `name`, under Cargo's temporary directory for this target
/// (`target/tmp`, not the system's, so that runs leave nothing behind outside `target`).
/// It is emptied the first time this test process asks for it, so files from an earlier
/// run never pass for this run's; later calls with the same name share it.
pub fn scratch_dir(name: &str) -> PathBuf {
    static PREPARED: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let mut prepared = PREPARED.lock().unwrap_or_else(|e| e.into_inner());
    if !prepared.iter().any(|p| p == name) {
        let _ = std::fs::remove_dir_all(&dir);
        prepared.push(name.to_string());
    }
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `contents` to the file `name` of the scratch directory `dir` ([`scratch_dir`])
/// and returns its path.
pub fn scratch_file(dir: &str, name: &str, contents: &str) -> PathBuf {
    let path = scratch_dir(dir).join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// The slowest decay `−max Re λ` of one segment's own PD loop with `h = 0`, the roots of
/// `s² + a1 s + a0` with `a0 = (EI* + c*k1)/I_p`, `a1 = (b + c*k2)/I_p` (eqs. 2, 15): half the
/// V-rate a quadratic certificate of that loop can reach.
pub fn loop_decay(s: &Segment, k1: f64, k2: f64) -> f64 {
    let ip = s.inertia_density();
    let (a0, a1) = (s.closed_loop_stiffness(k1) / ip, s.closed_loop_damping(k2) / ip);
    let disc = 0.25 * a1 * a1 - a0;
    if disc > 0.0 { 0.5 * a1 - disc.sqrt() } else { 0.5 * a1 }
}

/// Closed-form solution of `e'' + a1 e' + a0 e = 0`, `e(0) = e0`, `e'(0) = v0`:
/// returns `(e(t), e'(t))`.
pub fn second_order(a0: f64, a1: f64, e0: f64, v0: f64, t: f64) -> (f64, f64) {
    let disc = a1 * a1 - 4.0 * a0;
    if disc > 1e-12 {
        let s = disc.sqrt();
        let (r1, r2) = ((-a1 + s) / 2.0, (-a1 - s) / 2.0);
        let c1 = (v0 - r2 * e0) / (r1 - r2);
        let c2 = e0 - c1;
        (c1 * (r1 * t).exp() + c2 * (r2 * t).exp(), c1 * r1 * (r1 * t).exp() + c2 * r2 * (r2 * t).exp())
    } else if disc < -1e-12 {
        let (al, w) = (-a1 / 2.0, (-disc).sqrt() / 2.0);
        let b = (v0 - al * e0) / w;
        let (c, sn, ex) = ((w * t).cos(), (w * t).sin(), (al * t).exp());
        let e = ex * (e0 * c + b * sn);
        let de = al * e + ex * (-e0 * w * sn + b * w * c);
        (e, de)
    } else {
        let al = -a1 / 2.0;
        let b = v0 - al * e0;
        let ex = (al * t).exp();
        ((e0 + b * t) * ex, (b + al * (e0 + b * t)) * ex)
    }
}

/// The linear closed loop under PD with linear feedforward: per component
/// `I_p ë + (b + c* k2) ė + (EI* + c* k1) e = 0`. Exact state at `t` from `y0`.
pub fn linear_closed_loop_exact(arm: &Arm, k1: f64, k2: f64, target: &[Vector2<f64>], y0: &[f64], t: f64) -> Vec<f64> {
    let n2 = 2 * arm.n_segments();
    let mut y = vec![0.0; 2 * n2];
    for (i, s) in arm.segments().iter().enumerate() {
        let a0 = (s.effective_stiffness() + s.input_gain() * k1) / s.inertia_density();
        let a1 = (s.damping() + s.input_gain() * k2) / s.inertia_density();
        for c in 0..2 {
            let k = 2 * i + c;
            let (e, de) = second_order(a0, a1, y0[k] - target[i][c], y0[n2 + k], t);
            y[k] = target[i][c] + e;
            y[n2 + k] = de;
        }
    }
    y
}

/// An underdamped, non-stiff arm for order studies: `I_p = 1`, `b = 0.2`, default `c, EI, l`.
pub fn smooth_arm() -> Arm {
    let seg = Segment::new(SegmentParams { inertia_density: 1.0, damping: 0.2, ..Default::default() }).unwrap();
    Arm::uniform(2, seg).unwrap()
}

/// Counts right-hand-side calls independently of the integrator's own statistics.
pub struct Counting<S> {
    pub inner: S,
    pub calls: u64,
}

impl<S: OdeSystem> OdeSystem for Counting<S> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        self.calls += 1;
        self.inner.rhs(t, y, dy)
    }
    fn second_order_split(&self) -> Option<usize> {
        self.inner.second_order_split()
    }
}

/// Integrates `sys` from `(t0, y0)` to `t_end` with `integ`, returning the final state.
pub fn integrate_to(integ: &mut dyn Integrator, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64], t_end: f64) -> Vec<f64> {
    integ.init(sys, t0, y0).unwrap();
    while integ.t() < t_end {
        integ.step(sys, t_end).unwrap();
    }
    integ.y().to_vec()
}

/// Max-norm distance.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Least-squares slope of `log(err)` against `log(h)`.
pub fn observed_order(hs: &[f64], errs: &[f64]) -> f64 {
    let xs: Vec<f64> = hs.iter().map(|h| h.ln()).collect();
    let ys: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let num: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let den: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    num / den
}

/// `Φ_T` of one segment's zero-order-hold PD loop, computed independently of the
/// certifier: `steps` classical RK4 steps of `ẋ = A x − B_u K x_k` over one period `t`
/// from `x_k = e_1, e_2` (column `j` is the state reached from `e_j`).
pub fn held_loop_phi(
    c: &flexarm::stability::PlantCoefficients,
    k1: f64,
    k2: f64,
    t: f64,
    steps: usize,
) -> [[f64; 2]; 2] {
    let mut phi = [[0.0; 2]; 2];
    for col in 0..2 {
        let x0 = if col == 0 { [1.0, 0.0] } else { [0.0, 1.0] };
        let u = -(k1 * x0[0] + k2 * x0[1]);
        let f = |x: [f64; 2]| {
            [x[1], (c.input_gain * u - c.damping * x[1] - c.effective_stiffness * x[0]) / c.inertia_density]
        };
        let h = t / steps as f64;
        let mut x = x0;
        for _ in 0..steps {
            let a = f(x);
            let b = f([x[0] + 0.5 * h * a[0], x[1] + 0.5 * h * a[1]]);
            let cc = f([x[0] + 0.5 * h * b[0], x[1] + 0.5 * h * b[1]]);
            let d = f([x[0] + h * cc[0], x[1] + h * cc[1]]);
            for i in 0..2 {
                x[i] += h / 6.0 * (a[i] + 2.0 * b[i] + 2.0 * cc[i] + d[i]);
            }
        }
        phi[0][col] = x[0];
        phi[1][col] = x[1];
    }
    phi
}

/// The spectral radius of a real 2×2 matrix, from its trace and determinant.
pub fn spectral_radius(m: &[[f64; 2]; 2]) -> f64 {
    let tr = m[0][0] + m[1][1];
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let disc = 0.25 * tr * tr - det;
    if disc >= 0.0 {
        let r = disc.sqrt();
        (0.5 * tr + r).abs().max((0.5 * tr - r).abs())
    } else {
        det.sqrt()
    }
}

/// The largest `|κ − κ_d|` of the scenario's own run at its last sample (a run that
/// diverges counts as infinitely far).
pub fn final_distance(scenario: &flexarm::scenario::Scenario) -> f64 {
    let target = scenario.prepare().unwrap().target;
    let run = scenario.run().unwrap();
    let Ok(traj) = run.completed() else { return f64::INFINITY };
    let last = traj.len() - 1;
    (0..target.len()).map(|i| (traj.kappa(last, i) - target[i]).amax()).fold(0.0, f64::max)
}
