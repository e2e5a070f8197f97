"""`flexarm.montecarlo` is `flexarm montecarlo`: the same rows, bit for bit, as numpy arrays."""

import csv
import math
import subprocess
import warnings

import numpy as np
import pytest

import flexarm
from conftest import assert_sigint_interrupts

COLUMNS = [
    "index", "seed", "inertia", "damping", "elastic", "stiffness", "length", "k1", "k2",
    "final_error", "settling_time", "overshoot", "peak_torque", "diverged", "steps",
]


def read_cli_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == COLUMNS
    return rows[1:]


def test_montecarlo_columns_are_the_cli_csv_bit_for_bit(cli, tmp_path):
    out = tmp_path / "mc.csv"
    subprocess.run(
        [cli, "montecarlo", "fig5-bench", "--runs", "24", "--seed", "5", "--spread", "0.3", "--out", str(out)],
        check=True, capture_output=True,
    )
    rows = read_cli_csv(out)
    study = flexarm.montecarlo("fig5-bench", runs=24, seed=5, spread=0.3)
    assert set(COLUMNS) <= set(study)
    for c, name in enumerate(COLUMNS):
        column = study[name]
        assert column.shape == (24,), name
        for r, row in enumerate(rows):
            text = row[c]
            if name == "diverged":
                assert bool(column[r]) == (text == "true"), (name, r)
            elif name == "settling_time" and text == "":
                assert math.isnan(column[r]), (name, r)
            elif name in ("index", "seed", "steps"):
                assert int(column[r]) == int(text), (name, r)
            else:
                # The CLI writes the shortest round-trip form: the same bits when read back.
                assert column[r] == float(text), (name, r, column[r], text)
    summary = study["summary"]
    assert summary["runs"] == 24
    assert summary["failures"] == sum(r[COLUMNS.index("diverged")] == "true" for r in rows)


def test_montecarlo_rows_do_not_depend_on_the_thread_count():
    one = flexarm.montecarlo("fig5-bench", runs=12, seed=9, threads=1)
    two = flexarm.montecarlo("fig5-bench", runs=12, seed=9, threads=2)
    for name in COLUMNS:
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)


def test_montecarlo_draws_stay_within_the_spread_of_the_nominal_plant():
    s = flexarm.scenario("fig5-bench")
    study = flexarm.montecarlo(s, runs=50, seed=1, spread=0.1)
    for name, nominal in [(k, s["plant"][k]) for k in ("inertia", "damping", "elastic", "stiffness", "length")] + [
        ("k1", s["controller"]["k1"]), ("k2", s["controller"]["k2"])
    ]:
        ratio = study[name] / nominal
        assert np.all((ratio >= 0.9 - 1e-12) & (ratio <= 1.1 + 1e-12)), name
        assert ratio.std() > 0.02, name  # really drawn, not the nominal value


def test_montecarlo_bad_options_raise_value_error_naming_the_option():
    with pytest.raises(ValueError, match="spread"):
        flexarm.montecarlo("fig5", runs=3, seed=1, spread=1.5)
    with pytest.raises(ValueError, match="threads"):
        flexarm.montecarlo("fig5", runs=3, seed=1, threads=0)
    bad = flexarm.scenario("fig5")
    bad["controller"]["k1"] = -1.0
    with pytest.raises(ValueError, match="k1"):
        flexarm.montecarlo(bad, runs=3, seed=1)


@pytest.mark.parametrize(
    "call",
    [
        "flexarm.gain_map('fig5', k1=(0.0, 60.0, 400), k2=(0.0, 20.0, 400))",
        "flexarm.montecarlo(long, runs=100000, seed=1)",
    ],
)
def test_sigint_interrupts_a_long_study_within_a_second(call):
    assert_sigint_interrupts('long = flexarm.scenario("fig5-bench")\nlong["t_end"] = 100.0', call)


def test_montecarlo_warns_when_the_fixed_step_leaves_the_flow_of_a_loop_in_its_box():
    # fig5-bench with k2 = 64, mu = -0.6 under rk4 at dt = 4 ms: the nominal loop passes
    # rk4's stability check, a corner of the +-20 % box does not (as `flexarm montecarlo`).
    s = flexarm.scenario("fig5-bench")
    s["controller"]["k2"] = 64.0
    s["h"]["mu"] = -0.6
    s["integrator"] = {"method": "rk4", "dt": 0.004}
    with pytest.warns(RuntimeWarning, match="does not follow the loop's flow.* of the study's 128 corners, the first"):
        flexarm.montecarlo(s, runs=3, seed=1)
    s["integrator"]["dt"] = 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        flexarm.montecarlo(s, runs=3, seed=1)
    # Gravity couples the segments, which the check does not see: said, not passed over.
    s["h"] = {"model": "gravity", "g": -1000.0}
    with pytest.warns(RuntimeWarning, match="does not see"):
        flexarm.montecarlo(s, runs=3, seed=1)
