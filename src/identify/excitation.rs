//! Test signals for identification experiments: a chirp or a PRBS torque added to a control
//! law's output, so that `τ`, `κ` and `κ̇` are not collinear (under a plain PD law they
//! nearly are, `τ ≈ τ_d − K1 e − K2 ė`).

use std::f64::consts::TAU;

use crate::control::{Controller, LawDescription};
use crate::error::{Error, Result, require_positive};
use crate::model::Arm;

/// A test torque `s_j(t)` per torque component `j` (layout `[τ_θ1, τ_q1, …]`). Every
/// component gets its own phase (chirp) or bit sequence (PRBS) drawn from `seed`, so the
/// segments' and components' excitations are uncorrelated. A pure function of `t`: a run
/// is reproducible and the signal allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Excitation {
    /// A linear frequency sweep from `band[0]` to `band[1]` Hz, repeated every `sweep`
    /// seconds: `s_j(t) = a·sin(2π(f0·u + (f1 − f0)·u²/(2·sweep)) + φ_j)`, `u = t mod sweep`.
    Chirp {
        /// Amplitude `a`, N·m.
        amplitude: f64,
        /// `[f0, f1]`, Hz, `0 ≤ f0 < f1`.
        band: [f64; 2],
        /// Sweep duration, s.
        sweep: f64,
        /// Seed of the per-component phases `φ_j`.
        seed: u64,
    },
    /// A pseudo-random binary sequence `±a`, one independent fair bit per component every
    /// `T = 1/(2·band[1])` s (the bit rate puts the signal's power below `band[1]`): bit
    /// `k` holds on `[kT, (k + 1)T)`. `band[0]` is the lowest frequency of interest and
    /// only checked (`< band[1]`).
    Prbs {
        /// Amplitude `a`, N·m.
        amplitude: f64,
        /// `[f0, f1]`, Hz, `0 ≤ f0 < f1`.
        band: [f64; 2],
        /// Seed of the bit sequences.
        seed: u64,
    },
}

impl Excitation {
    /// Checks the amplitude, the band and the sweep duration.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `amplitude`, `band` (its upper end) or `sweep`.
    pub fn validate(&self) -> Result<()> {
        let (amplitude, band) = match *self {
            Excitation::Chirp { amplitude, band, sweep, .. } => {
                require_positive("sweep", sweep)?;
                (amplitude, band)
            }
            Excitation::Prbs { amplitude, band, .. } => (amplitude, band),
        };
        require_positive("amplitude", amplitude)?;
        if !(band[0].is_finite() && band[0] >= 0.0) {
            return Err(Error::invalid("band", band[0], "the lower band edge must be finite and >= 0 Hz"));
        }
        if !(band[1].is_finite() && band[1] > band[0]) {
            return Err(Error::invalid("band", band[1], "the upper band edge must be finite and above the lower one"));
        }
        if self.bit_period().is_some_and(|t| t <= 0.0) {
            return Err(Error::invalid("band", band[1], "gives a PRBS bit period of 0 s (2 band[1] overflows)"));
        }
        Ok(())
    }

    /// The amplitude: `|s_j(t)| ≤ amplitude` for every component and time.
    pub fn amplitude(&self) -> f64 {
        match *self {
            Excitation::Chirp { amplitude, .. } | Excitation::Prbs { amplitude, .. } => amplitude,
        }
    }

    /// The test torque of component `j` at time `t`.
    pub fn value(&self, j: usize, t: f64) -> f64 {
        match *self {
            Excitation::Chirp { amplitude, band: [f0, f1], sweep, seed } => {
                let u = t.rem_euclid(sweep);
                let phase = TAU * unit(mix(seed, j as u64, u64::MAX));
                amplitude * (TAU * (f0 * u + (f1 - f0) * u * u / (2.0 * sweep)) + phase).sin()
            }
            Excitation::Prbs { band: [_, f1], .. } => self.prbs_bit(j, (t * 2.0 * f1).floor().max(0.0) as u64),
        }
    }

    /// A PRBS's bit period `T = 1/(2·band[1])`; `None` for a chirp.
    pub fn bit_period(&self) -> Option<f64> {
        match *self {
            Excitation::Chirp { .. } => None,
            Excitation::Prbs { band: [_, f1], .. } => Some(1.0 / (2.0 * f1)),
        }
    }

    /// Bit `bit` of a PRBS's component `j`, `±amplitude` (0 for a chirp, which has none).
    fn prbs_bit(&self, j: usize, bit: u64) -> f64 {
        match *self {
            Excitation::Chirp { .. } => 0.0,
            Excitation::Prbs { amplitude, seed, .. } => {
                if mix(seed, j as u64, bit) & 1 == 0 {
                    amplitude
                } else {
                    -amplitude
                }
            }
        }
    }
}

/// A stateless 64-bit hash of `(seed, component, index)` (the SplitMix64 finaliser over a
/// combination of the three): the PRBS bits and chirp phases as pure functions of their
/// indices.
fn mix(seed: u64, component: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(component.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(index.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `bits` mapped to `[0, 1)`.
fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 / (1u64 << 53) as f64
}

/// A law with a test torque added to its output: `τ = law(t, κ, κ̇, z) + s(t)`. States,
/// sampling and checks are the law's. An experiment, not a controller to certify: it
/// describes itself as [`LawDescription::Excited`], which the loop certificates refuse.
///
/// A PRBS on a continuous-time law jumps every bit period `T`: that is the wrapper's
/// [`switch_period`](Controller::switch_period), so a simulation restarts its integrator
/// at each bit and [`switch`](Controller::switch) latches the bit that holds just after
/// the instant (at `t + 10⁻⁶ T`) for every evaluation up to the next instant (a function
/// of `t` alone cannot give the stage at the end of one bit and the first stage of the
/// next each its own bit). Integrated through the jumps instead, an adaptive method cuts
/// its steps down to every one of them: on fig5-bench with a ±1 N·m PRBS at 40 bits/s
/// over 10 s, dopri5 at rtol 1e-8 takes 11 277 + 7 423 steps against 5 417 + 334 with the
/// restarts, and dop853 at rtol 1e-13 underflows its step at the 90th bit. From `t0 = 0` the instants are the bits' starts
/// and the applied signal is [`Excitation::value`]; a run from another `t0` switches at
/// `t0 + kT`, each interval taking the bit that holds at its start. The latch covers its
/// own interval only (to within `10⁻⁹ T`): at any other time, as when the emulated rig
/// samples the law itself after a simulation, the wrapper adds [`Excitation::value`]. On
/// a sampled law, or a law with switches of its own, that law's instants govern and the
/// PRBS is added as a function of `t`.
pub struct Excited<C> {
    law: C,
    excitation: Excitation,
    /// The PRBS bit latched at the last switch instant and that instant, if a simulation
    /// switches the wrapper.
    held: Option<(u64, f64)>,
}

impl<C: Controller> Excited<C> {
    /// `law` with `excitation` added.
    ///
    /// # Errors
    /// As [`Excitation::validate`].
    pub fn new(law: C, excitation: Excitation) -> Result<Self> {
        excitation.validate()?;
        Ok(Excited { law, excitation, held: None })
    }

    /// The latched bit if `t` lies in its interval (to within `10⁻⁹ T` at either end).
    fn latched(&self, t: f64) -> Option<u64> {
        let (bit, start) = self.held?;
        let period = self.excitation.bit_period()?;
        let slack = 1e-9 * period;
        (t >= start - slack && t <= start + period + slack).then_some(bit)
    }

    /// Whether this wrapper switches its PRBS itself: the law has no instants of its own.
    fn switches_itself(&self) -> bool {
        self.excitation.bit_period().is_some()
            && self.law.sample_period().is_none()
            && self.law.switch_period().is_none()
    }

    /// The test signal.
    pub fn excitation(&self) -> &Excitation {
        &self.excitation
    }
}

impl<C: Controller> Controller for Excited<C> {
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        self.law.torque(t, kappa, dkappa, state, tau);
        for (j, tj) in tau.iter_mut().enumerate() {
            *tj += match self.latched(t) {
                Some(bit) => self.excitation.prbs_bit(j, bit),
                None => self.excitation.value(j, t),
            };
        }
    }

    fn state_dim(&self) -> usize {
        self.law.state_dim()
    }

    fn initial_state(&self, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        self.law.initial_state(kappa, dkappa, state);
    }

    fn state_derivative(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], dstate: &mut [f64]) {
        self.law.state_derivative(t, kappa, dkappa, state, dstate);
    }

    fn sample_period(&self) -> Option<f64> {
        self.law.sample_period()
    }

    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        self.law.sample(t, kappa, dkappa, state);
    }

    fn switch_period(&self) -> Option<f64> {
        if self.switches_itself() { self.excitation.bit_period() } else { self.law.switch_period() }
    }

    fn switch(&mut self, t: f64) {
        match self.excitation.bit_period().filter(|_| self.switches_itself()) {
            // The bit that holds just after `t`: from t0 = 0, `t` is a few ulps off `kT`,
            // on either side, and this is bit `k`; from another t0 an instant half a bit
            // off every start is no tie.
            Some(period) => self.held = Some(((t / period + 1e-6).floor().max(0.0) as u64, t)),
            None => self.law.switch(t),
        }
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        self.law.check(arm)
    }

    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Excited { inner: Box::new(self.law.describe()), amplitude: self.excitation.amplitude() }
    }
}
