"""`gain_map`: the CLI's grid and values as numpy arrays."""

import csv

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
