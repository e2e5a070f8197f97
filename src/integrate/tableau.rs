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
    /// A second, lower-order error estimate `h Σ e3_j k_j`. When present the scaled error is
    /// Hairer's DOP853 combination `‖err‖² / √(‖err‖² + 0.01 ‖err3‖²)`, which behaves like the
    /// high-order estimate but stays safe where it is accidentally small.
    pub e3: Option<&'static [f64]>,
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
        e3: None,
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
        e3: None,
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

    /// Dormand & Prince's 8(5,3) pair (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.10; the
    /// coefficients of Hairer's `dop853.f`): twelve stages plus the FSAL stage, with the
    /// combined fifth/third-order error estimate of [`Tableau::e3`]. No continuous extension
    /// is included, so an adaptive run steps onto every output time.
    // The published digits are kept verbatim so the table can be checked against the source.
    #[allow(clippy::excessive_precision)]
    pub const DOP853: Tableau = Tableau {
        name: "dop853",
        c: &[
            0.0,
            0.526001519587677318785587544488e-01,
            0.789002279381515978178381316732e-01,
            0.118350341907227396726757197510,
            0.281649658092772603273242802490,
            0.333333333333333333333333333333,
            0.25,
            0.307692307692307692307692307692,
            0.651282051282051282051282051282,
            0.6,
            0.857142857142857142857142857142,
            1.0,
            1.0,
        ],
        a: &[
            &[],
            &[5.26001519587677318785587544488e-2],
            &[1.97250569845378994544595329183e-2, 5.91751709536136983633785987549e-2],
            &[2.95875854768068491816892993775e-2, 0.0, 8.87627564304205475450678981324e-2],
            &[
                2.41365134159266685502369798665e-1,
                0.0,
                -8.84549479328286085344864962717e-1,
                9.24834003261792003115737966543e-1,
            ],
            &[
                3.7037037037037037037037037037e-2,
                0.0,
                0.0,
                1.70828608729473871279604482173e-1,
                1.25467687566822425016691814123e-1,
            ],
            &[
                3.7109375e-2,
                0.0,
                0.0,
                1.70252211019544039314978060272e-1,
                6.02165389804559606850219397283e-2,
                -1.7578125e-2,
            ],
            &[
                3.70920001185047927108779319836e-2,
                0.0,
                0.0,
                1.70383925712239993810214054705e-1,
                1.07262030446373284651809199168e-1,
                -1.53194377486244017527936158236e-2,
                8.27378916381402288758473766002e-3,
            ],
            &[
                6.24110958716075717114429577812e-1,
                0.0,
                0.0,
                -3.36089262944694129406857109825,
                -8.68219346841726006818189891453e-1,
                2.75920996994467083049415600797e1,
                2.01540675504778934086186788979e1,
                -4.34898841810699588477366255144e1,
            ],
            &[
                4.77662536438264365890433908527e-1,
                0.0,
                0.0,
                -2.48811461997166764192642586468,
                -5.90290826836842996371446475743e-1,
                2.12300514481811942347288949897e1,
                1.52792336328824235832596922938e1,
                -3.32882109689848629194453265587e1,
                -2.03312017085086261358222928593e-2,
            ],
            &[
                -9.3714243008598732571704021658e-1,
                0.0,
                0.0,
                5.18637242884406370830023853209,
                1.09143734899672957818500254654,
                -8.14978701074692612513997267357,
                -1.85200656599969598641566180701e1,
                2.27394870993505042818970056734e1,
                2.49360555267965238987089396762,
                -3.0467644718982195003823669022,
            ],
            &[
                2.27331014751653820792359768449,
                0.0,
                0.0,
                -1.05344954667372501984066689879e1,
                -2.00087205822486249909675718444,
                -1.79589318631187989172765950534e1,
                2.79488845294199600508499808837e1,
                -2.85899827713502369474065508674,
                -8.87285693353062954433549289258,
                1.23605671757943030647266201528e1,
                6.43392746015763530355970484046e-1,
            ],
            &[
                5.42937341165687622380535766363e-2,
                0.0,
                0.0,
                0.0,
                0.0,
                4.45031289275240888144113950566,
                1.89151789931450038304281599044,
                -5.8012039600105847814672114227,
                3.1116436695781989440891606237e-1,
                -1.52160949662516078556178806805e-1,
                2.01365400804030348374776537501e-1,
                4.47106157277725905176885569043e-2,
            ],
        ],
        b: &[
            5.42937341165687622380535766363e-2,
            0.0,
            0.0,
            0.0,
            0.0,
            4.45031289275240888144113950566,
            1.89151789931450038304281599044,
            -5.8012039600105847814672114227,
            3.1116436695781989440891606237e-1,
            -1.52160949662516078556178806805e-1,
            2.01365400804030348374776537501e-1,
            4.47106157277725905176885569043e-2,
            0.0,
        ],
        e: Some(&[
            0.1312004499419488073250102996e-1,
            0.0,
            0.0,
            0.0,
            0.0,
            -0.1225156446376204440720569753e1,
            -0.4957589496572501915214079952,
            0.1664377182454986536961530415e1,
            -0.3503288487499736816886487290,
            0.3341791187130174790297318841,
            0.8192320648511571246570742613e-1,
            -0.2235530786388629525884427845e-1,
            0.0,
        ]),
        e3: Some(&[
            5.42937341165687622380535766363e-2 - 0.244094488188976377952755905512,
            0.0,
            0.0,
            0.0,
            0.0,
            4.45031289275240888144113950566,
            1.89151789931450038304281599044,
            -5.8012039600105847814672114227,
            3.1116436695781989440891606237e-1 - 0.733846688281611857341361741547,
            -1.52160949662516078556178806805e-1,
            2.01365400804030348374776537501e-1,
            4.47106157277725905176885569043e-2 - 0.220588235294117647058823529412e-1,
            0.0,
        ]),
        dense: None,
        order: 8,
        error_order: 7,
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
        if s == 0
            || self.a.len() != s
            || self.b.len() != s
            || self.e.is_some_and(|e| e.len() != s)
            || self.e3.is_some_and(|e| e.len() != s)
        {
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
        if self.e3.is_some_and(|e| e.iter().sum::<f64>().abs() > 1e-12) {
            return fail("e3 does not sum to 0".into());
        }
        if self.e3.is_some() && self.e.is_none() {
            return fail("e3 needs e".into());
        }
        if self.fsal
            && (self.c[s - 1] != 1.0 || self.b[s - 1] != 0.0 || self.a[s - 1].iter().zip(self.b).any(|(a, b)| a != b))
        {
            return fail("fsal requires c_s = 1 and a_s = b".into());
        }
        Ok(())
    }
}

/// A singly diagonally implicit Runge–Kutta method: stage `i` solves
/// `K_i = f(t + c_i h, y + h Σ_{j<i} a_ij K_j + hγ K_i)` with the same diagonal `γ` for
/// every stage; the solution is `y + h Σ b_j K_j`, the embedded one `y + h Σ b̂_j K_j`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SdirkTableau {
    /// The diagonal `γ`.
    pub gamma: f64,
    /// Nodes `c_i`.
    pub c: &'static [f64],
    /// Row `i` holds `a_i0 … a_i,i−1` (below the diagonal).
    pub a: &'static [&'static [f64]],
    /// Weights of the propagated solution.
    pub b: &'static [f64],
    /// Weights of the embedded solution.
    pub b_hat: &'static [f64],
    /// Order of the embedded solution.
    pub error_order: u32,
}

impl SdirkTableau {
    /// Hairer & Wanner's SDIRK4 (*Solving ODEs II*, Table IV.6.5): five stages with
    /// `γ = 1/4`, order 4, embedded order 3, L-stable and stiffly accurate (`a_5 = b`).
    pub const SDIRK4: SdirkTableau = SdirkTableau {
        gamma: 0.25,
        c: &[0.25, 0.75, 11.0 / 20.0, 0.5, 1.0],
        a: &[
            &[],
            &[0.5],
            &[17.0 / 50.0, -1.0 / 25.0],
            &[371.0 / 1360.0, -137.0 / 2720.0, 15.0 / 544.0],
            &[25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0],
        ],
        b: &[25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0, 0.25],
        b_hat: &[59.0 / 48.0, -17.0 / 96.0, 225.0 / 32.0, -85.0 / 12.0, 0.0],
        error_order: 3,
    };

    /// Number of stages.
    pub fn stages(&self) -> usize {
        self.c.len()
    }
}
