"""`certify`: the CLI's document, and soundness against a numpy adversary."""

import json
import subprocess

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm
from conftest import GOLDEN
from reference import Plant


def contained(sub, full, path=""):
    """Every key and value of `sub` is in `full` (floats bit for bit)."""
    if isinstance(sub, dict):
        assert isinstance(full, dict), path
        for k, v in sub.items():
            assert k in full, f"{path}.{k} missing"
            contained(v, full[k], f"{path}.{k}")
    else:
        assert sub == full, f"{path}: {sub!r} != {full!r}"


@pytest.mark.parametrize("name", flexarm.scenarios())
def test_certify_holds_every_frozen_cli_field(name):
    frozen = json.loads((GOLDEN / f"certify-{name}.json").read_text())
    contained(frozen, flexarm.certify(name))


@pytest.mark.parametrize("name", ["fig5", "fig6-caption"])
def test_certify_is_the_cli_document(cli, name):
    out = subprocess.run([cli, "certify", name, "--json"], check=True, capture_output=True, text=True).stdout
    assert flexarm.certify(name) == json.loads(out)


def uncertain(eta_class, eta1, eta2, k1=20.0, k2=8.0):
    s = flexarm.scenario("fig5")
    s["uncertainty"] = {"class": eta_class, "eta1": eta1, "eta2": eta2}
    s["controller"]["k1"], s["controller"]["k2"] = k1, k2
    s["initial"] = {"kappa": [[0.3, -0.2], [-0.1, 0.25]], "dkappa": [[1.0, -2.0], [0.5, 0.0]]}
    return s


def worst_h(plant, P, eta_class, eta1, eta2):
    """The admissible Delta-h that maximises dV/dt for V = sum_k x_k' P x_k, x_k = (e_k, e_k'):
    w = m v/|v| with v_k = B' P x_k, B = (0, 2/(l I_p)) (eq. 2), and m the largest magnitude
    the class allows on the stacked norms (eqs. 8-9): min(eta1|e|, eta2|e'|) for "both",
    eta1|e| + eta2|e'| for "sum"."""
    b2 = 2.0 / (plant.length * plant.ip)

    def h(kappa, dkappa):
        e = kappa - plant.target
        v = b2 * (P[1, 0] * e + P[1, 1] * dkappa)
        ne, nde, nv = np.linalg.norm(e), np.linalg.norm(dkappa), np.linalg.norm(v)
        m = min(eta1 * ne, eta2 * nde) if eta_class == "both" else eta1 * ne + eta2 * nde
        return m * v / nv if nv > 0 else np.zeros_like(v)

    return h


@pytest.mark.parametrize(
    "check,eta_class,eta1,eta2",
    [("tight", "both", 1.0, 1.0), ("tight", "sum", 0.5, 0.2), ("corrected", "sum", 0.3, 0.1), ("tight", "both", 3.0, 0.5)],
)
def test_certified_rate_survives_the_worst_admissible_h(check, eta_class, eta1, eta2):
    s = uncertain(eta_class, eta1, eta2)
    report = flexarm.certify(s)
    c = report[check]
    assert c["certified"], report
    assert report["bound"] == {"class": eta_class, "eta1": eta1, "eta2": eta2}
    P, rate = np.array(c["p"]), c["rate"]
    plant = Plant(s)
    t = np.linspace(0.0, 3.0, 601)

    def lyapunov():
        sol = solve_ivp(lambda _, y: plant.rhs(y, plant.torque(y)), (0, 3), plant.y0, method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13)
        assert sol.success
        n2 = 2 * plant.n
        e = sol.y[:n2] - plant.target[:, None]
        de = sol.y[n2:]
        return P[0, 0] * (e * e).sum(0) + 2 * P[0, 1] * (e * de).sum(0) + P[1, 1] * (de * de).sum(0)

    nominal = lyapunov()
    # The scenario's h is 0 and the feedforward is exact, so Delta-h is the adversary alone.
    plant.extra_h = worst_h(plant, P, eta_class, eta1, eta2)
    V = lyapunov()
    envelope = V[0] * np.exp(-rate * t)
    worst = np.max(V[1:] / envelope[1:])
    print(f"{check} {eta_class}({eta1}, {eta2}): rate {rate:.4f}, max V/envelope over t > 0 = {worst:.4f}")
    assert np.all(V <= envelope * (1 + 1e-7))
    # The adversary does push: V rises above its course without uncertainty.
    assert np.any(V[1:] > nominal[1:] * (1 + 1e-6))


def test_printed_conditions_are_never_reported_sound():
    for name in flexarm.scenarios():
        assert flexarm.certify(name)["printed"]["sound"] is False


def test_uncertainty_beyond_any_certificate_is_not_certified():
    report = flexarm.certify(uncertain("both", 1e6, 1e6))
    for check in ("corrected", "tight"):
        assert report[check]["certified"] is False
        assert report[check]["rate"] is None and report[check]["p"] is None
        assert report[check]["failure"] is not None
