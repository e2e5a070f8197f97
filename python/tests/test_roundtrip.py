"""dict -> TOML -> dict round trips, read back by flexarm and by an independent TOML parser."""

import pytest

import flexarm


def without_none(d):
    if isinstance(d, dict):
        return {k: without_none(v) for k, v in d.items() if v is not None}
    return d


@pytest.mark.parametrize("name", flexarm.scenarios())
def test_dict_to_toml_to_dict_is_the_identity(name):
    d = flexarm.scenario(name)
    toml = flexarm.to_toml(d)
    assert flexarm.scenario(toml) == d
    assert flexarm.scenario(flexarm.to_toml(toml)) == d


@pytest.mark.parametrize("name", flexarm.scenarios())
def test_toml_text_reads_back_with_tomllib(name):
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    d = flexarm.scenario(name)
    assert tomllib.loads(flexarm.to_toml(name)) == without_none(d)


def test_edited_dict_round_trips_and_runs():
    d = flexarm.scenario("fig5")
    d["controller"]["k1"] = 12.5
    d["t_end"] = 0.5
    back = flexarm.scenario(flexarm.to_toml(d))
    assert back == d
    assert flexarm.simulate(back).t[-1] == 0.5


def test_scenarios_lists_the_built_ins():
    names = flexarm.scenarios()
    assert "fig5" in names and "fig5-bench" in names
    for n in names:
        assert flexarm.scenario(n)["segments"] >= 1
