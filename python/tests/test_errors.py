"""Every class of bad input raises ValueError naming the key, with the CLI's one line."""

import json
import subprocess

import numpy as np
import pytest

import flexarm


def fig5(**changes):
    s = flexarm.scenario("fig5")
    for path, value in changes.items():
        table, _, key = path.rpartition("__")
        (s[table] if table else s)[key] = value
    return s


BAD = {
    # class: (scenario dict, key the message must name)
    "negative gain": (fig5(controller__k1=-1.0), "controller.k1"),
    "non-positive plant constant": (fig5(plant__inertia=0.0), "plant.inertia"),
    "wrong type": (fig5(controller__k2="high"), "controller.k2"),
    "unknown key": (fig5(plant__mass=1.0), "mass"),
    "unknown law": (fig5(controller__law="lqr"), "lqr"),
    "wrong number of target rows": (fig5(target__kappa=[[0.1, 0.2]]), "target.kappa"),
    "non-positive output step": (fig5(output_dt=0.0), "output_dt"),
    "zero segments": (fig5(segments=0), "segments"),
    "bad integrator tolerance": (fig5(integrator__rtol=-1.0), "integrator.rtol"),
    "unknown h model": (fig5(h={"model": "magic"}), "magic"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_dict_raises_value_error_naming_the_key(case):
    scenario, key = BAD[case]
    for call in (flexarm.simulate, flexarm.certify, flexarm.scenario):
        if call is flexarm.scenario and case not in ("wrong type", "unknown key", "unknown law", "unknown h model"):
            continue  # scenario() only parses; range checks happen when a run is prepared
        with pytest.raises(ValueError) as err:
            call(scenario)
        message = str(err.value)
        assert key in message, message
        assert "\n" not in message


@pytest.mark.parametrize("case", sorted(BAD))
def test_message_is_the_line_the_cli_prints(cli, tmp_path, case):
    scenario, _ = BAD[case]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(scenario))
    out = subprocess.run([cli, "simulate", str(path)], capture_output=True, text=True)
    assert out.returncode == 2
    with pytest.raises(ValueError) as err:
        flexarm.simulate(path)
    assert out.stderr.strip() == f"flexarm: error: {err.value}"


def test_toml_errors_carry_the_line_as_in_the_cli(cli, tmp_path):
    text = flexarm.to_toml("fig5").replace("k1 = 20.0", "k1 = -20.0")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    line = 1 + text[: text.index("k1 = -20.0")].count("\n")
    with pytest.raises(ValueError, match=rf"controller\.k1 \(line {line}\)"):
        flexarm.simulate(text)
    with pytest.raises(ValueError) as err:
        flexarm.simulate(path)
    out = subprocess.run([cli, "simulate", str(path)], capture_output=True, text=True)
    assert out.stderr.strip() == f"flexarm: error: {err.value}"


def test_toml_syntax_error_names_the_line():
    with pytest.raises(ValueError, match="line 2"):
        flexarm.simulate("segments = 2\nt_end = = 3\n")


def test_unknown_name_and_missing_file():
    with pytest.raises(ValueError, match="no such built-in scenario or file.*fig5"):
        flexarm.simulate("fig7")
    with pytest.raises(ValueError, match="nowhere.toml: cannot read"):
        flexarm.simulate("nowhere.toml")


def test_bad_gain_grid_names_the_keyword():
    for k1 in [(5.0, 1.0, 3), (0.0, 1.0, 0), (-1.0, 1.0, 3), (0.0, float("nan"), 3), (0.0, 1.0, 1), (1.0, 2.0)]:
        with pytest.raises(ValueError, match="k1"):
            flexarm.gain_map("fig5", k1=k1, k2=(1, 2, 2))


def test_wrong_python_type_is_a_type_error():
    with pytest.raises(TypeError):
        flexarm.simulate(42)
    with pytest.raises(TypeError):
        flexarm.gain_map("fig5", k1="1:2:3", k2=(1, 2, 2))


def diverging():
    # Explicit RK4 with a step far outside its stability region (poles near -38 1/s, dt = 0.5 s).
    s = fig5(t_end=200.0, output_dt=0.5)
    s["integrator"] = {"method": "rk4", "rtol": 1e-8, "atol": 1e-10, "dt": 0.5}
    return s


def test_diverged_error_keeps_the_partial_trajectory():
    with pytest.raises(flexarm.DivergedError) as err:
        flexarm.simulate(diverging())
    e = err.value
    partial = e.trajectory
    assert isinstance(e, RuntimeError)
    assert 0.0 < e.t < 200.0 and "diverged" in str(e)
    n = len(partial.t)
    assert n > 2 and partial.t[-1] <= e.t
    assert partial.kappa.shape == (n, 2, 2) and partial.tip.shape == (n, 3)
    assert np.all(np.isfinite(partial.kappa))
    # The samples are those of the same run stopped before the blow-up (fixed steps: equal bit for bit).
    s = diverging()
    s["t_end"] = float(partial.t[-1])
    prefix = flexarm.simulate(s)
    assert np.array_equal(prefix.t, partial.t)
    assert np.array_equal(prefix.kappa, partial.kappa)
    assert np.array_equal(prefix.tau, partial.tau)
