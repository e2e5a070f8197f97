"""`simulate` against an independent numpy model integrated by scipy's DOP853."""

import numpy as np
import pytest

import flexarm
from reference import Plant, integrate


@pytest.mark.parametrize("name", flexarm.scenarios())
def test_curvatures_match_scipy_dop853_within_1e_7(name):
    scenario = flexarm.scenario(name)
    run = flexarm.simulate(name)
    plant = Plant(scenario)
    ref = integrate(plant, run.t)
    n2 = 2 * scenario["segments"]
    kappa_diff = np.max(np.abs(run.kappa.reshape(len(run.t), n2) - ref[:, :n2]))
    dkappa_diff = np.max(np.abs(run.dkappa.reshape(len(run.t), n2) - ref[:, n2:]))
    print(f"{name}: max |kappa - scipy| = {kappa_diff:.3e}, max |dkappa - scipy| = {dkappa_diff:.3e}")
    assert kappa_diff <= 1e-7
    # The rates carry the stiffer poles' error; same order as the curvatures' here.
    assert dkappa_diff <= 1e-6


def test_arrays_have_the_documented_shapes_and_layout():
    scenario = flexarm.scenario("platform")
    run = flexarm.simulate("platform")
    n, segs = len(run.t), scenario["segments"]
    assert run.t.shape == (n,)
    assert run.kappa.shape == run.dkappa.shape == run.tau.shape == (n, segs, 2)
    assert run.tip.shape == (n, 3)
    assert len(run) == n
    # Output every output_dt from 0 to t_end, ends included.
    np.testing.assert_allclose(run.t, np.linspace(0.0, scenario["t_end"], n), rtol=0, atol=1e-12)
    assert run.t[0] == 0.0 and run.t[-1] == scenario["t_end"]
    # Segment 3's target is (-1.2, 1.8): the last axis is (theta, q).
    np.testing.assert_allclose(run.kappa[-1, 2], scenario["target"]["kappa"][2], atol=1e-3)
    assert set(run.stats) >= {"rhs_evals", "accepted_steps", "rejected_steps"}
    assert run.stats["rhs_evals"] > run.stats["accepted_steps"] > 0


def test_torque_is_the_pd_law_of_the_recorded_state():
    # Eq. (15) with eq. (11)'s feedforward, evaluated in numpy on the returned samples.
    scenario = flexarm.scenario("fig5-bench")
    run = flexarm.simulate(scenario)
    plant = Plant(scenario)
    n = len(run.t)
    y = np.concatenate([run.kappa.reshape(n, -1), run.dkappa.reshape(n, -1)], axis=1)
    tau = np.array([plant.torque(row) for row in y])
    np.testing.assert_allclose(run.tau.reshape(n, -1), tau, rtol=0, atol=1e-12)


def test_straight_arm_tip_is_on_the_axis_at_full_length():
    # kappa = 0 at t = 0: the backbone is the straight line of length N*l along z (eq. 1).
    scenario = flexarm.scenario("fig5")
    run = flexarm.simulate("fig5")
    total = scenario["segments"] * scenario["plant"]["length"]
    np.testing.assert_allclose(run.tip[0], [0.0, 0.0, total], atol=1e-15)
    # A bent arm is shorter along z and never longer than its length.
    assert np.all(np.linalg.norm(run.tip, axis=1) <= total + 1e-12)
    assert run.tip[-1, 2] < total


def test_the_five_inputs_give_the_same_run(tmp_path):
    d = flexarm.scenario("fig5")
    toml = flexarm.to_toml("fig5")
    path = tmp_path / "fig5.toml"
    path.write_text(toml)
    import json

    runs = [
        flexarm.simulate("fig5"),
        flexarm.simulate(d),
        flexarm.simulate(toml),
        flexarm.simulate(json.dumps(d)),
        flexarm.simulate(path),
        flexarm.simulate(str(path)),
    ]
    for r in runs[1:]:
        assert np.array_equal(r.kappa, runs[0].kappa)
        assert np.array_equal(r.t, runs[0].t)


def test_simulate_writes_what_the_cli_csv_holds(cli, tmp_path):
    import subprocess

    out = tmp_path / "fig5.csv"
    subprocess.run([cli, "simulate", "fig5", "--out", str(out)], check=True, stderr=subprocess.DEVNULL)
    csv = np.loadtxt(out, delimiter=",", skiprows=1)
    run = flexarm.simulate("fig5")
    n = len(run.t)
    cols = [run.t[:, None]]
    for i in range(run.kappa.shape[1]):
        cols += [run.kappa[:, i], run.dkappa[:, i], run.tau[:, i]]
    cols.append(run.tip)
    mine = np.concatenate(cols, axis=1)
    # The CSV prints shortest round-trip decimals: equal bit for bit.
    assert mine.shape == csv.shape == (n, 1 + 6 * run.kappa.shape[1] + 3)
    assert np.array_equal(mine, csv)
