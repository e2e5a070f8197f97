"""An independent numpy model of the closed loop, written from the paper's equations.

Eq. (2), per segment i and component (theta, q), with the lumped constants of eq. (5):

    I_p kappa'' + b kappa' + EI* kappa - (2/l) h(kappa, kappa') = c* tau,
    EI* = EI/l - (l/2) c,   c* = l c / EI,

closed by the PD law of eq. (15) with the feedforward of eq. (11):

    tau = -k1 (kappa - kappa_d) - k2 kappa' + tau_d,
    tau_d = (EI* kappa_d - (2/l) h_nom(kappa_d, 0)) / c*,

where h_nom is the scenario's h (feedforward "model") or 0 (feedforward "linear"), and
tau_d = 0 for the literal law "pd". A discrete-time controller (``sample_period``) holds
tau from one sample instant k*T to the next.

Only the scenario dict is read (its inputs); nothing here comes from flexarm's outputs.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


class Plant:
    """The closed loop of one scenario dict, in the state layout y = (kappa, kappa')."""

    def __init__(self, scenario: dict):
        n = scenario["segments"]
        p = scenario["plant"]
        self.n = n
        self.ip = p["inertia"]
        self.b = p["damping"]
        self.length = p["length"]
        self.ei_star = p["stiffness"] / self.length - 0.5 * self.length * p["elastic"]
        self.c_star = self.length * p["elastic"] / p["stiffness"]
        self.target = np.asarray(scenario["target"]["kappa"], dtype=float).reshape(-1)
        c = scenario["controller"]
        self.k1, self.k2 = c["k1"], c["k2"]
        self.period = c.get("sample_period")
        if c.get("torque_limit") is not None:
            raise NotImplementedError("torque_limit")
        self.h_spec = scenario["h"]
        law = c["law"]
        if law == "pd":
            self.tau_d = np.zeros(2 * n)
        else:
            h_nom = self.h(self.target, np.zeros(2 * n)) if c.get("feedforward", "model") == "model" else 0.0
            self.tau_d = (self.ei_star * self.target - 2.0 / self.length * h_nom) / self.c_star
        init = scenario.get("initial") or {}
        kappa0 = init.get("kappa") or [[0.0, 0.0]] * n
        dkappa0 = init.get("dkappa") or [[0.0, 0.0]] * n
        self.y0 = np.concatenate([np.ravel(kappa0), np.ravel(dkappa0)]).astype(float)
        self.extra_h = None  # an added h(kappa, kappa') (the adversary), or None

    def h(self, kappa, dkappa):
        model = self.h_spec["model"]
        if model == "none":
            return np.zeros_like(kappa)
        if model == "sine-viscous":
            return self.h_spec["a"] * np.sin(self.length * kappa) + self.h_spec["mu"] * dkappa
        raise NotImplementedError(model)

    def torque(self, y):
        n2 = 2 * self.n
        kappa, dkappa = y[:n2], y[n2:]
        return -self.k1 * (kappa - self.target) - self.k2 * dkappa + self.tau_d

    def rhs(self, y, tau):
        n2 = 2 * self.n
        kappa, dkappa = y[:n2], y[n2:]
        h = self.h(kappa, dkappa)
        if self.extra_h is not None:
            h = h + self.extra_h(kappa, dkappa)
        ddkappa = (self.c_star * tau + 2.0 / self.length * h - self.b * dkappa - self.ei_star * kappa) / self.ip
        return np.concatenate([dkappa, ddkappa])


def integrate(plant: Plant, times: np.ndarray, rtol: float = 1e-12, atol: float = 1e-14) -> np.ndarray:
    """The states at ``times`` (shape (n, 4N)) by scipy's DOP853."""
    t0, t_end = 0.0, float(times[-1])
    if plant.period is None:
        sol = solve_ivp(
            lambda t, y: plant.rhs(y, plant.torque(y)),
            (t0, t_end),
            plant.y0,
            method="DOP853",
            t_eval=times,
            rtol=rtol,
            atol=atol,
        )
        assert sol.success, sol.message
        return sol.y.T
    # Zero-order hold: integrate each sample interval with the torque sampled at its start.
    out = np.empty((len(times), plant.y0.size))
    y = plant.y0.copy()
    k = 0
    T = plant.period
    while True:
        a = k * T
        b = min((k + 1) * T, t_end)
        if t_end - b < 1e-9 * T:
            b = t_end
        tau = plant.torque(y)
        sol = solve_ivp(lambda t, yy: plant.rhs(yy, tau), (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        assert sol.success, sol.message
        # The state is continuous across a sample, so a time on the boundary may come from
        # either side.
        inside = (times >= a - 1e-9 * T) & (times <= b + 1e-9 * T)
        if inside.any():
            out[inside] = sol.sol(times[inside]).T
        y = sol.y[:, -1]
        if b >= t_end:
            return out
        k += 1
