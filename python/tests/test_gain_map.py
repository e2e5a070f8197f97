"""`gain_map`: the CLI's grid and values as numpy arrays."""

import csv
import subprocess

import numpy as np
import pytest

import flexarm
from conftest import GOLDEN


@pytest.mark.parametrize("name", ["fig5", "platform"])
def test_gain_map_is_the_frozen_cli_map(name):
    m = flexarm.gain_map(name, k1=(1, 40, 5), k2=(0.5, 12, 4))
    rows = list(csv.DictReader((GOLDEN / f"gain-map-{name}.csv").open()))
    assert m["k1"].shape == (5,) and m["k2"].shape == (4,)
    for key in ("printed", "corrected", "tight", "corrected_rate", "tight_rate", "best_rate", "printed_claimed_rate"):
        assert m[key].shape == (5, 4), key
    num = lambda s: float(s) if s else np.nan  # noqa: E731
    for idx, r in enumerate(rows):
        i, j = divmod(idx, 4)
        assert m["k1"][i] == float(r["k1"]) and m["k2"][j] == float(r["k2"])
        assert m["printed"][i, j] == (r["printed"] == "true")
        assert m["corrected"][i, j] == bool(r["corrected_rate"])
        assert m["tight"][i, j] == bool(r["tight_rate"])
        for key in ("corrected_rate", "tight_rate", "best_rate"):
            np.testing.assert_equal(m[key][i, j], num(r[key]))


def test_gain_map_agrees_with_certify_at_each_point():
    m = flexarm.gain_map("fig5", k1=(0, 30, 3), k2=(0, 8, 3))
    s = flexarm.scenario("fig5")
    s["uncertainty"] = None
    for i, a in enumerate(m["k1"]):
        for j, b in enumerate(m["k2"]):
            s["controller"]["k1"], s["controller"]["k2"] = float(a), float(b)
            r = flexarm.certify({k: v for k, v in s.items() if v is not None})
            assert m["tight"][i, j] == r["tight"]["certified"]
            if r["tight"]["certified"]:
                assert m["tight_rate"][i, j] == r["tight"]["rate"]


@pytest.mark.parametrize("name", ["fig5", "platform", "fig5-bench"])
def test_gain_map_has_the_cli_maps_configured_columns(cli, name):
    # The configured loop's columns against the CLI's own CSV of the same grid.
    m = flexarm.gain_map(name, k1=(1, 40, 3), k2=(0.5, 12, 2))
    out = subprocess.run(
        [cli, "gain-map", name, "--k1", "1:40:3", "--k2", "0.5:12:2"], capture_output=True, text=True, check=True
    )
    rows = list(csv.DictReader(out.stdout.splitlines()))
    num = lambda s: float(s) if s else np.nan  # noqa: E731
    for idx, r in enumerate(rows):
        i, j = divmod(idx, 2)
        assert m["applies_to_configured_loop"][i, j] == (r["applies_to_configured_loop"] == "true")
        assert m["configured"][i, j] == bool(r["configured_rate"])
        np.testing.assert_equal(m["configured_rate"][i, j], num(r["configured_rate"]))
        np.testing.assert_equal(m["configured_v_inf"][i, j], num(r["configured_v_inf"]))
        assert m["configured_refusal"][i][j] == (r["configured_refusal"] or None)
        assert m["configured_certificate"] == r["configured_certificate"]
    # fig5's loop is the idealised one; the 500 Hz hold and fig5-bench's unbalanced h are not.
    assert m["applies_to_configured_loop"].all() == (name == "fig5")


def test_gain_map_refuses_gain_rows_by_key():
    s = flexarm.scenario("fig5")
    s["controller"]["k1"] = [[20.0, 20.0], [15.0, 15.0]]
    with pytest.raises(ValueError, match="controller.k1"):
        flexarm.gain_map(s, k1=(1, 2, 2), k2=(1, 2, 2))


def test_gain_map_names_a_bad_scenario_key_as_certify_does():
    s = flexarm.scenario("fig5")
    s["t_end"] = -1.0
    messages = []
    for call in (lambda: flexarm.certify(s), lambda: flexarm.gain_map(s, k1=(1, 2, 2), k2=(1, 2, 2))):
        with pytest.raises(ValueError, match="t_end") as e:
            call()
        messages.append(str(e.value))
    assert messages[0] == messages[1]
