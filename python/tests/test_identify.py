"""`flexarm.identify` recovers eq. (2)'s coefficients from a run simulated independently
(scipy, h = 0, chirp torques), and names the array or row of bad input."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm

# The default plant (I_p, b, c, EI, l) and its eq. (2) coefficients.
IP, B, C, EI, L = 0.05, 0.5, 0.8, 2.0, 0.5
EI_STAR, C_STAR = EI / L - 0.5 * L * C, L * C / EI
P1, P2, P3 = C_STAR / IP, B / IP, EI_STAR / IP


def chirp(t, f0, f1, duration, phase):
    return np.sin(phase + 2 * math.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / duration))


def exact_run(duration=10.0, rate=500.0):
    """One segment driven open loop by chirp torques: κ̈ = p1 τ − p2 κ̇ − p3 κ."""
    tau = lambda t: np.array([chirp(t, 0.2, 5.0, duration, 0.0), 0.7 * chirp(t, 0.3, 4.0, duration, 1.0)])  # noqa: E731

    def rhs(t, y):
        k, dk = y[:2], y[2:]
        return np.concatenate([dk, P1 * tau(t) - P2 * dk - P3 * k])

    t = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    sol = solve_ivp(rhs, (0.0, t[-1]), np.zeros(4), method="DOP853", t_eval=t, rtol=1e-12, atol=1e-14)
    assert sol.success
    n = len(t)
    return {
        "t": t,
        "kappa": sol.y[:2].T.reshape(n, 1, 2),
        "dkappa": sol.y[2:].T.reshape(n, 1, 2),
        "tau": np.array([tau(s) for s in t]).reshape(n, 1, 2),
    }


def test_identify_recovers_the_coefficients_of_an_independently_simulated_run():
    fit = flexarm.identify(exact_run(), length=[L], inertia=[IP])
    est = fit["estimates"][0]
    for name, truth in [("p1", P1), ("p2", P2), ("p3", P3)]:
        assert abs(est[name] - truth) <= 1e-4 * truth, (name, est[name], truth)
    # Noise-free data leave only quadrature error, which the (noise) box need not cover;
    # the box must still hold its own estimate.
    box = fit["box"][0]
    for name in ("p1", "p2", "p3"):
        lo, hi = box[name]
        assert lo <= est[name] <= hi, (name, lo, hi, est[name])
    for key in ("estimates", "box", "confidence", "condition_number", "effective_sample_count", "eta"):
        assert key in fit, key
    assert fit["confidence"] == 0.95


def test_identify_names_what_is_wrong_with_the_run():
    run = exact_run(duration=2.0)
    with pytest.raises(ValueError, match="tau"):
        flexarm.identify({k: v for k, v in run.items() if k != "tau"})
    bad = dict(run, kappa=run["kappa"].copy())
    bad["kappa"][17, 0, 1] = float("nan")
    with pytest.raises(ValueError, match=r"kappa_q_1.*row 17|row 17.*kappa_q_1"):
        flexarm.identify(bad)
    still = dict(run, tau=np.ones_like(run["tau"]))
    with pytest.raises(ValueError, match="torque|excit"):
        flexarm.identify(still)
    with pytest.raises(ValueError, match="length"):
        flexarm.identify(run, length=[0.5, 0.5], inertia=[0.05])
