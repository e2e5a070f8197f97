//! The floor for `fig5/dopri5/*`: fig5-bench (and its `N`-segment scaling arm) integrated by
//! a plain, monomorphised Dormand–Prince 5(4) written out by hand — no traits, no dynamic
//! calls, no tableau tables — with exactly the controller of
//! [`ExplicitRk::dopri5`](flexarm::integrate::ExplicitRk::dopri5): Hairer's first step, the
//! RMS error norm over `atol + rtol·max(|y|, |y_new|)`, safety 0.9, factors in [0.2, 10], no
//! growth right after a rejection, FSAL. Its sine is the one flexarm evaluates (fdlibm's
//! kernel polynomial on |x| ≤ π/4, libm outside), so it does the same arithmetic and takes
//! the same steps to the bit (checked when the bench starts): the time ratio is the cost of
//! flexarm's abstractions per step, not of a different sine.

/// The closed loop of fig5-bench for `N` identical segments: eq. (2) with the PD law plus
/// linear feedforward and `h = a·sin(lκ) + μκ̇`, as plain numbers.
pub struct Plant {
    pub inverse_inertia: f64,
    pub damping: f64,
    pub effective_stiffness: f64,
    pub input_gain: f64,
    pub two_over_length: f64,
    pub length: f64,
    pub k1: f64,
    pub k2: f64,
    pub a: f64,
    pub mu: f64,
    /// `κ_d` per component (length `2N`).
    pub target: Vec<f64>,
    /// `τ_d` per component (length `2N`).
    pub feedforward: Vec<f64>,
}

impl Plant {
    /// `dy = f(y)` for `y = (κ, κ̇)`.
    #[inline(always)]
    fn rhs(&self, y: &[f64], dy: &mut [f64]) {
        let n2 = self.target.len();
        let (kappa, dkappa) = y.split_at(n2);
        let (dpos, dvel) = dy.split_at_mut(n2);
        let (kappa, dkappa, dpos, dvel) = (&kappa[..n2], &dkappa[..n2], &mut dpos[..n2], &mut dvel[..n2]);
        let (target, tau_d) = (&self.target[..n2], &self.feedforward[..n2]);
        for k in 0..n2 {
            let (kap, dk) = (kappa[k], dkappa[k]);
            let h = self.a * sin(self.length * kap) + self.mu * dk;
            let tau = -self.k1 * (kap - target[k]) - self.k2 * dk + tau_d[k];
            dpos[k] = dk;
            dvel[k] =
                (self.input_gain * tau + self.two_over_length * h - self.damping * dk - self.effective_stiffness * kap)
                    * self.inverse_inertia;
        }
    }
}

/// `sin x`: fdlibm's `__kernel_sin` polynomial where |x| ≤ π/4, libm elsewhere — a copy of
/// flexarm's on purpose: the floor calls no crate code, yet must do the same arithmetic.
#[inline(always)]
#[allow(clippy::excessive_precision)]
fn sin(x: f64) -> f64 {
    if x.abs() > std::f64::consts::FRAC_PI_4 {
        return libm_sin(x);
    }
    const S1: f64 = -1.666_666_666_666_663_243_48e-1;
    const S2: f64 = 8.333_333_333_322_489_461_24e-3;
    const S3: f64 = -1.984_126_982_985_794_931_34e-4;
    const S4: f64 = 2.755_731_370_707_006_767_89e-6;
    const S5: f64 = -2.505_076_025_340_686_341_95e-8;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    let z = x * x;
    let v = z * x;
    let r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    x + v * (S1 + z * r)
}

/// Out of line, so that the range test stays a branch (inlined, LLVM may evaluate both sides).
#[cold]
#[inline(never)]
fn libm_sin(x: f64) -> f64 {
    x.sin()
}

/// What one run did: the final state and the work counters.
pub struct Run {
    pub y: Vec<f64>,
    pub accepted: u64,
    pub rejected: u64,
    pub evals: u64,
}

/// Dormand–Prince 5(4) from rest over `[0, t_end]`.
pub fn dopri5(p: &Plant, rtol: f64, atol: f64, t_end: f64) -> Run {
    const A21: f64 = 1.0 / 5.0;
    const A31: f64 = 3.0 / 40.0;
    const A32: f64 = 9.0 / 40.0;
    const A41: f64 = 44.0 / 45.0;
    const A42: f64 = -56.0 / 15.0;
    const A43: f64 = 32.0 / 9.0;
    const A51: f64 = 19372.0 / 6561.0;
    const A52: f64 = -25360.0 / 2187.0;
    const A53: f64 = 64448.0 / 6561.0;
    const A54: f64 = -212.0 / 729.0;
    const A61: f64 = 9017.0 / 3168.0;
    const A62: f64 = -355.0 / 33.0;
    const A63: f64 = 46732.0 / 5247.0;
    const A64: f64 = 49.0 / 176.0;
    const A65: f64 = -5103.0 / 18656.0;
    const B1: f64 = 35.0 / 384.0;
    const B3: f64 = 500.0 / 1113.0;
    const B4: f64 = 125.0 / 192.0;
    const B5: f64 = -2187.0 / 6784.0;
    const B6: f64 = 11.0 / 84.0;
    const E1: f64 = 71.0 / 57600.0;
    const E3: f64 = -71.0 / 16695.0;
    const E4: f64 = 71.0 / 1920.0;
    const E5: f64 = -17253.0 / 339200.0;
    const E6: f64 = 22.0 / 525.0;
    const E7: f64 = -1.0 / 40.0;

    let n = 2 * p.target.len();
    let mut y = vec![0.0; n];
    let mut ynew = vec![0.0; n];
    let mut ys = vec![0.0; n];
    let [mut k1, mut k2, mut k3, mut k4, mut k5, mut k6, mut k7] = std::array::from_fn(|_| vec![0.0; n]);
    p.rhs(&y, &mut k1);
    let mut evals = 1;

    // Hairer's first step.
    let rms = |s: f64| (s / n as f64).sqrt();
    let scale = |v: f64| atol + rtol * v.abs();
    let d0 = rms(y.iter().map(|&v| (v / scale(v)).powi(2)).sum());
    let d1 = rms(y.iter().zip(&k1).map(|(&v, &f)| (f / scale(v)).powi(2)).sum());
    let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
    let h0 = h0.min(t_end);
    for i in 0..n {
        ys[i] = y[i] + h0 * k1[i];
    }
    p.rhs(&ys, &mut k2);
    evals += 1;
    let d2 = rms((0..n).map(|i| ((k2[i] - k1[i]) / scale(y[i])).powi(2)).sum()) / h0;
    let h1 = if d1 <= 1e-15 && d2 <= 1e-15 { (h0 * 1e-3).max(1e-6) } else { (0.01 / d1.max(d2)).powf(0.2) };
    let mut h = (100.0 * h0).min(h1).min(t_end);

    let (mut t, mut accepted, mut rejected, mut after_reject) = (0.0, 0, 0, false);
    while t < t_end {
        // As flexarm: the step is `t_new − t` as represented, and one that reaches
        // `t_end` (or falls short of it by a sliver) ends there.
        let t_new = if t + h >= t_end - 1e-9 * h { t_end } else { t + h };
        let step = t_new - t;
        let clipped = t_new == t_end && step < h;
        for i in 0..n {
            ys[i] = y[i] + step * (A21 * k1[i]);
        }
        p.rhs(&ys, &mut k2);
        for i in 0..n {
            ys[i] = y[i] + step * (A31 * k1[i] + A32 * k2[i]);
        }
        p.rhs(&ys, &mut k3);
        for i in 0..n {
            ys[i] = y[i] + step * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        }
        p.rhs(&ys, &mut k4);
        for i in 0..n {
            ys[i] = y[i] + step * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        }
        p.rhs(&ys, &mut k5);
        for i in 0..n {
            ys[i] = y[i] + step * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        }
        p.rhs(&ys, &mut k6);
        for i in 0..n {
            ynew[i] = y[i] + step * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        }
        p.rhs(&ynew, &mut k7);
        evals += 6;
        let mut sum = 0.0;
        for i in 0..n {
            let err = step * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            let sc = atol + rtol * y[i].abs().max(ynew[i].abs());
            sum += (err / sc) * (err / sc);
        }
        let norm = rms(sum);
        let raw = if norm == 0.0 { 10.0 } else { 0.9 * norm.powf(-0.2) };
        if norm <= 1.0 {
            let f = raw.min(10.0);
            let f = if after_reject { f.min(1.0) } else { f };
            after_reject = false;
            h = if clipped { h.max(step * f) } else { step * f };
            t = t_new;
            std::mem::swap(&mut y, &mut ynew);
            std::mem::swap(&mut k1, &mut k7);
            accepted += 1;
        } else {
            after_reject = true;
            h = step * raw.clamp(0.2, 1.0);
            rejected += 1;
        }
    }
    Run { y, accepted, rejected, evals }
}
