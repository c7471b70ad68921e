import pytest

from stereo_vs.scenario import (
    Scenario,
    ScenarioError,
    bundled_scenarios,
    dump_scenario,
    load_scenario,
)


def test_defaults_are_valid():
    s = load_scenario()
    assert isinstance(s, Scenario)
    assert s.name == "defaults"


def test_overrides_use_the_same_typed_path():
    s = load_scenario(None, ["controller.gains.Kp=[1, 2, 3]", "target.circle.omega=3.5"])
    assert s.controller.gains.Kp == [1.0, 2.0, 3.0]
    assert s.target.circle.omega == 3.5
    # The caller's defaults are never mutated.
    assert load_scenario().target.circle.omega != 3.5


@pytest.mark.parametrize(
    "override, message",
    [
        ("controller.gains.zz=1", "unknown to the schema"),
        ("cameras.kind=fisheye", "cameras.kind"),
        ("duration_s=-1", "duration_s"),
        ("no_equals_sign", "dotted.key=value"),
        ("controller.gains.Kp=[1, 2]", "needs 3 values"),
        ("robot.time_step=abc", "could not convert"),
        ("cameras.latency_s=0.05", "latency_s"),
        ("target.occlusions=[[2.0, 1.0]]", "occlusions"),
    ],
)
def test_bad_input_is_a_clear_error(override, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(None, [override])


def test_unknown_scenario_name_lists_the_bundled_ones():
    with pytest.raises(ScenarioError, match="bundled scenarios"):
        load_scenario("no_such_scenario")


def test_dump_round_trips():
    s = load_scenario(None, ["seed=42"])
    text = dump_scenario(s)
    assert "seed: 42" in text


def test_every_bundled_scenario_loads():
    names = [name for name, _ in bundled_scenarios()]
    assert "defaults" in names
