//! Butcher tableaus for the explicit Runge–Kutta engine.

use crate::error::{Error, Result};

/// An explicit Runge–Kutta method as a Butcher tableau, optionally with an embedded error
/// estimate. Stage `i` evaluates `f(t + c_i h, y + h Σ_{j<i} a_ij k_j)`; the solution is
/// `y + h Σ b_j k_j`; the error estimate is `h Σ e_j k_j` with `e = b − b̂`.
///
/// Add your own method by filling the fields and calling [`Tableau::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tableau {
    /// Short name, used by [`Integrator::name`](crate::integrate::Integrator::name).
    pub name: &'static str,
    /// Nodes `c_i` (one per stage, `c_0 = 0`).
    pub c: &'static [f64],
    /// Row `i` holds `a_i0 … a_i,i−1` (row 0 is empty).
    pub a: &'static [&'static [f64]],
    /// Weights `b_j` of the propagated solution.
    pub b: &'static [f64],
    /// Error weights `e_j = b_j − b̂_j`, or `None` for a method without error estimate.
    pub e: Option<&'static [f64]>,
    /// Order of the propagated solution.
    pub order: u32,
    /// Order of the embedded solution (sets the step-size exponent `1/(q+1)`).
    pub error_order: u32,
    /// Continuous extension: row `j` holds `p_j1 … p_jd` with
    /// `y(t + θh) = y + h Σ_j k_j Σ_m p_jm θ^m` (`None`: cubic Hermite dense output).
    pub dense: Option<&'static [&'static [f64]]>,
    /// First-same-as-last: the last stage is `f(t + h, y_new)` (`c_s = 1`, `a_s = b`) and is
    /// reused as the next step's first stage, saving one evaluation per step.
    pub fsal: bool,
}

impl Tableau {
    /// The classical fourth-order Runge–Kutta method.
    pub const RK4: Tableau = Tableau {
        name: "rk4",
        c: &[0.0, 0.5, 0.5, 1.0],
        a: &[&[], &[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]],
        b: &[1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
        e: None,
        dense: None,
        order: 4,
        error_order: 4,
        fsal: false,
    };

    /// Dormand–Prince 5(4) (Dormand & Prince 1980; Hairer, Nørsett & Wanner, Table II.5.2),
    /// local extrapolation, FSAL, with Shampine's (1986) fourth-order continuous extension
    /// (the one scipy's `RK45` and Hairer's `dopri5` use).
    pub const DOPRI5: Tableau = Tableau {
        name: "dopri5",
        c: &[0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0],
        a: &[
            &[],
            &[1.0 / 5.0],
            &[3.0 / 40.0, 9.0 / 40.0],
            &[44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0],
            &[19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0],
            &[9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0],
            &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
        ],
        b: &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0, 0.0],
        e: Some(&[71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0]),
        dense: Some(&[
            &[1.0, -8048581381.0 / 2820520608.0, 8663915743.0 / 2820520608.0, -12715105075.0 / 11282082432.0],
            &[0.0, 0.0, 0.0, 0.0],
            &[0.0, 131558114200.0 / 32700410799.0, -68118460800.0 / 10900136933.0, 87487479700.0 / 32700410799.0],
            &[0.0, -1754552775.0 / 470086768.0, 14199869525.0 / 1410260304.0, -10690763975.0 / 1880347072.0],
            &[0.0, 127303824393.0 / 49829197408.0, -318862633887.0 / 49829197408.0, 701980252875.0 / 199316789632.0],
            &[0.0, -282668133.0 / 205662961.0, 2019193451.0 / 616988883.0, -1453857185.0 / 822651844.0],
            &[0.0, 40617522.0 / 29380423.0, -110615467.0 / 29380423.0, 69997945.0 / 29380423.0],
        ]),
        order: 5,
        error_order: 4,
        fsal: true,
    };

    /// Number of stages.
    pub fn stages(&self) -> usize {
        self.c.len()
    }

    /// Checks shapes, `Σ_j a_ij = c_i`, `Σ b = 1`, `Σ e = 0` and the FSAL property.
    ///
    /// # Errors
    /// [`Error::Unsupported`] describing the first inconsistency.
    pub fn validate(&self) -> Result<()> {
        let s = self.c.len();
        let fail = |what: String| Err(Error::Unsupported(format!("tableau {}: {what}", self.name)));
        if s == 0 || self.a.len() != s || self.b.len() != s || self.e.is_some_and(|e| e.len() != s) {
            return fail("c, a, b and e must have one entry per stage".into());
        }
        for (i, row) in self.a.iter().enumerate() {
            if row.len() != i {
                return fail(format!("row {i} of a must have {i} entries"));
            }
            if (row.iter().sum::<f64>() - self.c[i]).abs() > 1e-12 {
                return fail(format!("row {i} of a does not sum to c[{i}]"));
            }
        }
        if (self.b.iter().sum::<f64>() - 1.0).abs() > 1e-12 {
            return fail("b does not sum to 1".into());
        }
        if let Some(p) = self.dense {
            if p.len() != s || p.iter().any(|row| row.len() != p[0].len()) {
                return fail("dense must have one row per stage, all of one length".into());
            }
            // At θ = 1 the extension must reproduce the step: Σ_m p_jm = b_j.
            if p.iter().zip(self.b).any(|(row, b)| (row.iter().sum::<f64>() - b).abs() > 1e-12) {
                return fail("dense rows must sum to b at θ = 1".into());
            }
        }
        if self.e.is_some_and(|e| e.iter().sum::<f64>().abs() > 1e-12) {
            return fail("e does not sum to 0".into());
        }
        if self.fsal
            && (self.c[s - 1] != 1.0 || self.b[s - 1] != 0.0 || self.a[s - 1].iter().zip(self.b).any(|(a, b)| a != b))
        {
            return fail("fsal requires c_s = 1 and a_s = b".into());
        }
        Ok(())
    }
}
