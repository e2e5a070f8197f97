"""`flexarm.design` is `flexarm design --json`, and its gains certify the rate it claims."""

import json
import subprocess

import pytest

import flexarm


def boxed():
    s = flexarm.scenario("fig5")
    s["uncertainty"] = {"stiffness": [1.8, 2.2], "elastic": [0.72, 0.88]}
    return s


def test_design_is_the_cli_document_and_its_gains_certify_the_rate(cli, tmp_path):
    s = boxed()
    path = tmp_path / "boxed.toml"
    path.write_text(flexarm.to_toml(s))
    out = subprocess.run([cli, "design", str(path), "--rate", "10", "--json"], check=True, capture_output=True, text=True)
    d = flexarm.design(s, rate=10.0)
    assert d == json.loads(out.stdout)
    assert d["rate"] >= 10.0
    # Independently of the design search: the scenario with those gains certifies
    # robustly at the designed rate.
    s["controller"]["k1"], s["controller"]["k2"] = d["k1"][0][0], d["k2"][0][0]
    cert = flexarm.certify(s)
    assert cert["robust"]["certified"], cert["robust"]["reason"]
    # certify refines to its 2 % tolerance, design until the rate asked for; with `rate`,
    # certify asks as design does (the CLI's `certify --rate`).
    assert cert["robust"]["rate"] >= 0.98 * 10.0
    asked = flexarm.certify(s, rate=10.0)["robust"]
    assert asked["certified"] and asked["rate"] >= 10.0, asked
    assert not flexarm.certify(s, rate=500.0)["robust"]["certified"]
    with pytest.raises(ValueError, match="rate"):
        flexarm.certify(s, rate=-1.0)


def test_a_non_uniform_arm_gets_rows_per_segment_as_the_cli_gives_them(cli, tmp_path):
    s = boxed()
    s["segment"] = [{"length": 0.4}]
    path = tmp_path / "skewed.toml"
    path.write_text(flexarm.to_toml(s))
    args = [cli, "design", str(path), "--rate", "20", "--json", "--per-component"]
    out = subprocess.run(args, check=True, capture_output=True, text=True)
    d = flexarm.design(s, rate=20.0, per_component=True)
    assert d == json.loads(out.stdout)
    assert len(d["k1"]) == 2 and (d["k1"][0], d["k2"][0]) != (d["k1"][1], d["k2"][1]), d
    assert all(row[0] == row[1] for row in d["k1"] + d["k2"])
    # The rows certify the rate (within certify's tolerance) when written back.
    s["controller"]["k1"], s["controller"]["k2"] = d["k1"], d["k2"]
    cert = flexarm.certify(s)
    assert cert["robust"]["certified"] and cert["robust"]["rate"] >= 0.98 * 20.0


def test_design_refuses_an_unreachable_rate_and_says_what_is_reachable():
    with pytest.raises(ValueError, match="largest certifiable rate"):
        flexarm.design(boxed(), rate=40.0, k1_max=1.0, k2_max=1.0)
    with pytest.raises(ValueError, match="rate"):
        flexarm.design(boxed(), rate=-1.0)
