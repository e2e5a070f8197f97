//! A scenario's gain map: at every `(k1, k2)` of a grid, the idealised checks and the
//! certificate of the loop exactly as the scenario configures it with those gains.

use std::io::Write;

use super::{Scenario, ScenarioError};
use crate::stability::gain_map::GridCsv;
use crate::stability::{ConfiguredPoint, GainMap, GainPoint};
use crate::study::{Shard, StudyError};

impl Scenario {
    /// The scenario's uniform gains `(k1, k2)`, or the error naming `controller.k1` or
    /// `controller.k2` with `why` (which study needs one scalar gain) when it is written as
    /// per-segment rows.
    pub(crate) fn scalar_gains(&self, why: &str) -> Result<(f64, f64), ScenarioError> {
        let (k1, k2) = (&self.controller.k1, &self.controller.k2);
        match (k1.uniform(), k2.uniform()) {
            (Some(a), Some(b)) => Ok((a, b)),
            (None, _) => Err(ScenarioError::new("controller.k1", why)),
            (_, None) => Err(ScenarioError::new("controller.k2", why)),
        }
    }

    /// Whether the scenario can be swept by a gain map: its gains are one number each, not
    /// per-segment rows (the map sets one scalar gain for the whole arm).
    ///
    /// # Errors
    /// [`ScenarioError`] naming `controller.k1` or `controller.k2` written as rows.
    pub fn check_gain_map(&self) -> Result<(), ScenarioError> {
        self.scalar_gains(GAIN_ROWS).map(|_| ())
    }

    /// The gain-map point at `(k1, k2)`: the idealised checks ([`GainPoint::compute`] on
    /// the scenario's arm and class bound) and the scenario with those gains as it would
    /// run ([`ConfiguredPoint`]: its loop certificate, or its robust certificate when it
    /// gives a parameter box).
    ///
    /// # Errors
    /// [`ScenarioError`] naming `controller.k1`/`controller.k2` for per-segment gain rows
    /// (a map sweeps one scalar gain for the whole arm) or for a gain the scenario refuses,
    /// as [`Scenario::prepare`] for an invalid scenario, and naming `controller` when a
    /// certifier fails.
    pub fn gain_point(&self, k1: f64, k2: f64) -> Result<GainPoint, ScenarioError> {
        self.check_gain_map()?;
        let prepared = self.with_gains(k1, k2).prepare()?;
        let fail = |e: crate::Error| ScenarioError::new("controller", e.to_string());
        let point = GainPoint::compute(&prepared.arm, prepared.uncertainty, k1, k2).map_err(fail)?;
        let loop_certifier = prepared.loop_certifier().map_err(fail)?;
        let robust = match prepared.parameter_box {
            Some(_) => Some(prepared.robust_certifier().map_err(fail)?),
            None => None,
        };
        let configured = ConfiguredPoint::of(&loop_certifier, robust.as_ref()).map_err(fail)?;
        Ok(GainPoint { configured: Some(configured), ..point })
    }

    /// The gain map over `k1 × k2` ([`Scenario::gain_point`] at every point, row-major).
    ///
    /// # Errors
    /// As [`Scenario::gain_point`]; naming `k1`/`k2` for an empty grid.
    pub fn gain_map(&self, k1: &[f64], k2: &[f64]) -> Result<GainMap, ScenarioError> {
        for (key, grid) in [("k1", k1), ("k2", k2)] {
            if grid.is_empty() {
                return Err(ScenarioError::new(key, "a gain grid needs at least one value"));
            }
        }
        let mut points = Vec::with_capacity(k1.len() * k2.len());
        for &a in k1 {
            for &b in k2 {
                points.push(self.gain_point(a, b)?);
            }
        }
        let bound = self.prepare()?.uncertainty;
        Ok(GainMap { bound, k1: k1.to_vec(), k2: k2.to_vec(), points })
    }

    /// The points of `shard` of the grid `k1 × k2` (item `i·k2.len() + j` is
    /// `(k1[i], k2[j])`) as CSV to `out`: [`GainMap::CONFIGURED_CSV_HEADER`], then one
    /// [`GainPoint::to_csv`] line per point in grid order, on `threads` threads (rayon's
    /// global pool for `None`), calling `on_point` after each, through [`study::write_csv`](crate::study::write_csv).
    /// The bytes do not depend on `threads`; merged shards give the bytes of shard `0/1`,
    /// which are those of [`Scenario::gain_map`]'s [`GainMap::to_csv`].
    ///
    /// # Errors
    /// As [`Scenario::gain_point`] for a grid point, as [`StudyError::Item`] with its
    /// index; [`StudyError::Io`] (path `output`) if `out` fails.
    #[allow(clippy::too_many_arguments)]
    pub fn write_gain_map_csv(
        &self,
        k1: &[f64],
        k2: &[f64],
        shard: Shard,
        threads: Option<usize>,
        out: &mut dyn Write,
        output: &str,
        on_point: impl Fn() + Sync,
    ) -> Result<(), StudyError> {
        let point = |a, b| self.gain_point(a, b).map_err(|e| e.to_string());
        let grid = GridCsv { k1, k2, shard, threads, output };
        grid.write(GainMap::CONFIGURED_CSV_HEADER, point, on_point, out)
    }
}

/// Why a gain map refuses per-segment gain rows.
const GAIN_ROWS: &str =
    "gain-map sweeps one scalar gain for the whole arm; write it as a number (per-segment rows cannot be swept)";
