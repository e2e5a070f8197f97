"""Simulate, control and certify continuum arms (Ivanescu et al.'s lumped curvature model).

Every function takes a scenario as a dict (the scenario schema, as `scenario()` returns
it), a TOML or JSON string, a path (`str` or `os.PathLike`) or a built-in name (see
`scenarios()`). Bad input raises `ValueError` with the one line the `flexarm` CLI prints,
naming the key. Long computations release the GIL; Ctrl-C raises `KeyboardInterrupt`.
"""

import os
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Scenario = Union[Dict[str, Any], str, os.PathLike]
"""A scenario: dict, TOML/JSON text, path, or built-in name."""

Grid = Tuple[float, float, int]
"""`(min, max, steps)`: `steps` evenly spaced values from `min` to `max`, ends included."""

class Trajectory:
    """Sampled output of a run (`n` samples, `N` segments)."""

    t: npt.NDArray[np.float64]
    """Sample times, shape `(n,)`."""
    kappa: npt.NDArray[np.float64]
    """Curvatures, shape `(n, N, 2)`; the last axis is `(kappa_theta, kappa_q)` (eq. 6)."""
    dkappa: npt.NDArray[np.float64]
    """Curvature rates, shape `(n, N, 2)`."""
    tau: npt.NDArray[np.float64]
    """Cable torques applied at each sample, shape `(n, N, 2)`."""
    tip: npt.NDArray[np.float64]
    """Tip position `(x, y, z)` of the backbone (eq. 1), shape `(n, 3)`."""
    stats: Dict[str, int]
    """The integrator's work: `rhs_evals`, `accepted_steps`, `rejected_steps`,
    `jacobian_evals`, `lu_decompositions`, `newton_iterations`."""
    def __len__(self) -> int: ...

class DivergedError(RuntimeError):
    """A run that failed part-way (non-finite state, step-size underflow, step limit)."""

    t: float
    """The time of failure."""
    trajectory: Trajectory
    """The samples recorded before the failure."""

def simulate(scenario: Scenario) -> Trajectory:
    """Run a scenario, as `flexarm simulate` does.

    Raises `ValueError` for bad input and `DivergedError` when the run fails part-way.
    """

def certify(scenario: Scenario, *, rate: Optional[float] = None) -> Dict[str, Any]:
    """Check the scenario's gains against its uncertainty bound, as `flexarm certify --json`.

    Returns the CLI's document: `printed` (conditions (16)-(18) as printed, never sound),
    `corrected` and `tight` (`certified`, `rate`, `p`, `failure`), `k1`, `k2`, `bound`.
    With `rate`, the robust certificate asks whether the parameter box certifies that
    V-rate, as `flexarm certify --rate` (and `design`) do.
    """

def gain_map(scenario: Scenario, *, k1: Grid, k2: Grid) -> Dict[str, npt.NDArray[Any]]:
    """Run the three checks and the configured loop's certificate over a `(k1, k2)` grid,
    as `flexarm gain-map`.

    Returns `k1` `(a,)`, `k2` `(b,)`, and over the grid `(a, b)`: the idealised checks'
    certified masks `printed`, `corrected`, `tight` (bool) and rates
    `printed_claimed_rate`, `corrected_rate`, `tight_rate` (NaN where not certified) and
    `best_rate` (0 where nothing certifies); `applies_to_configured_loop` (bool: whether
    the idealised checks are about the loop as configured, which a zero-order hold,
    saturation, an unbalanced feedforward or an h outside the bound break); and the mask
    `configured` with `configured_rate` and `configured_v_inf` (NaN where not certified)
    of the certificate that covers the run as configured, which `configured_certificate`
    names (`"loop"`, or `"robust"` over the scenario's parameter box), and
    `configured_refusal`, `a` lists of `b` reasons (`None` where certified).

    Raises `ValueError` naming `controller.k1` or `controller.k2` when the scenario gives
    per-segment gain rows (a map sweeps one scalar gain).
    """

def montecarlo(
    scenario: Scenario, *, runs: int, seed: int, spread: float = 0.2, threads: Optional[int] = None
) -> Dict[str, Any]:
    """Run `runs` perturbed copies of the scenario, as `flexarm montecarlo`: every plant
    parameter and both gains scaled by factors drawn uniformly in `[1 - spread, 1 + spread]`,
    run `i` seeded from `(seed, i)` only, on `threads` threads (all cores for `None`); the
    rows do not depend on `threads`.

    Returns one array `(runs,)` per CSV column of `flexarm montecarlo` (`index`, `seed`,
    `inertia`, `damping`, `elastic`, `stiffness`, `length`, `k1`, `k2`, `final_error`,
    `settling_time` (NaN where a run never settles), `overshoot`, `peak_torque`, `diverged`
    (bool), `steps`) and `summary`, the document `--summary FILE` writes (`runs`,
    `failures`, `metrics`: per metric its count and quantiles).

    Raises `ValueError` for a bad scenario or option, naming it.
    """

def design(scenario: Scenario, *, rate: float, k1_max: float = 200.0, k2_max: float = 100.0) -> Dict[str, Any]:
    """Design gains, as `flexarm design --json`: the smallest `k1 <= k1_max` (within 2 %)
    and at it the `k2 <= k2_max` of the highest rate that certify the V-rate `rate` for
    every plant of the scenario's `[uncertainty]` parameter box (its own plant when it has
    no intervals).

    Returns `k1` and `k2` as `[theta, q]` per segment, `rate` and `certificate` (the robust
    certificate). Raises `ValueError` when no gains within the limits reach `rate`; the
    message gives the largest certifiable rate.
    """

def identify(
    run: Union[Trajectory, Dict[str, Any]],
    *,
    length: Optional[List[float]] = None,
    inertia: Optional[List[float]] = None,
    confidence: float = 0.95,
) -> Dict[str, Any]:
    """Fit eq. (2)'s coefficients `p1 = c*/I_p`, `p2 = b/I_p`, `p3 = EI*/I_p` per segment to
    a measured run, as `flexarm identify --json`. `run` is a `Trajectory` or a dict with
    `t` `(n,)` and `kappa`, `dkappa`, `tau` `(n, N, 2)` (`tau`: the torque actually applied).
    With `length` and `inertia` (one value for all segments or one per segment) the physical
    parameters are reported too.

    Returns `estimates`, `box` (simultaneous at `confidence`), `confidence`,
    `condition_number`, `effective_sample_count`, `eta`, `segments`, `window`. Raises
    `ValueError` naming the array, column or row of bad input, or saying what to change in
    an experiment that does not excite the model.
    """

def scenario(spec: Scenario) -> Dict[str, Any]:
    """A scenario as a dict of the scenario schema: a built-in by name, or any scenario
    `simulate` accepts, read and normalised (defaults filled in)."""

def to_toml(spec: Scenario) -> str:
    """A scenario as TOML text (what `flexarm scenario NAME` prints)."""

def scenarios() -> List[str]:
    """The names of the built-in scenarios."""
