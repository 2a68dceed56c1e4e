"""Scenario loading: shipped names, bases, overrides, and rejection of bad input."""

import math

import pytest

import ioc_mujoco
from ioc_mujoco.errors import ScenarioError
from ioc_mujoco.scenario_files import load


def test_shipped_scenarios_load_and_round_trip():
    for name in ("paper", "default"):
        s = load(name)
        assert load(s.to_dict()) == s
    paper = load("paper")
    assert paper.identifier.w_fixed == ((0.001, 8.0), (0.001, 9.0))
    assert paper.control.K[0] == ((90.0, 0.0), (0.0, 1.0))
    assert paper.control.P[0] == ((0.2, 0.1), (0.1, 0.2))
    assert paper.plant.initial_q == (1.0, -1.0)
    assert math.isinf(paper.evaluation.window[1])


def test_overrides_by_dotted_path():
    s = load("default", ["plant.integrator=implicitfast", "reference.1.omega=0.5", "seed=7"])
    assert s.plant.integrator == "implicitfast" and s.seed == 7
    assert s.reference[1].omega == 0.5


def base_dict():
    return load("default").to_dict()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"plant.colour": "red"}, "plant.colour: unknown key"),
        ({"bogus": 1}, "bogus: unknown key"),
        ({"duration": "long"}, "duration: must be a number"),
        ({"duration": math.nan}, "duration: must be finite"),
        ({"control.period": math.inf}, "control.period: must be finite"),
        ({"plant.initial_dq": [0.0]}, "plant.initial_dq: must have length 2"),
        ({"identifier.eta": [[0.8, 0.85]]}, "identifier.eta: must have length 2"),
        ({"identifier.eta": [[0.8, 1.5], [0.8, 0.85]]}, "identifier.eta: must lie in [0, 1]"),
        ({"control.P": [[[1, 2], [2, 1]], [[1, 0], [0, 1]]]}, "control.P[0]: must be positive"),
        ({"control.P": [[[1, 0.5], [0.4, 1]], [[1, 0], [0, 1]]]}, "control.P[0]: must be symm"),
        ({"control.K": [[[1, 0], [0, 0]], [[1, 0], [0, 1]]]}, "control.K[0]: must be nonsing"),
        ({"control.period": 0.0015}, "not an integer multiple of plant.timestep"),
        ({"plant.timestep": 0.0}, "plant.timestep: must be > 0"),
        ({"plant.integrator": "leapfrog"}, "plant.integrator: must be one of"),
        ({"identifier.R": True}, "identifier.R: must be one number or an array of length 2"),
        ({"seed": 1.5}, "seed: must be an integer"),
        ({"reference.0.kind": "square"}, "reference[0].kind: must be one of"),
        ({"reference.0.freq": 1.0}, "reference[0].freq: unknown key"),
        ({"evaluation.window": [10.0, 5.0]}, "evaluation.window: start 10.0 must be before"),
    ],
)
def test_bad_fields_are_named(change, message):
    with pytest.raises(ScenarioError) as err:
        load(base_dict(), change)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_field_and_bad_toml(tmp_path):
    data = base_dict()
    del data["identifier"]["Q"]
    with pytest.raises(ScenarioError, match="identifier.Q: missing"):
        load(data)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(bad)
    with pytest.raises(ScenarioError, match="file not found"):
        load(tmp_path / "none.toml")
    with pytest.raises(ScenarioError, match="no such shipped scenario"):
        load("nonexistent")


def test_base_inherits_and_overrides(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('base = "paper"\nname = "mine"\n[identifier]\nQ = 1.0\n')
    s = load(f)
    assert s.name == "mine" and s.identifier.Q == (1.0, 1.0)  # one number: every joint
    assert s.control.K == load("paper").control.K


def test_model_joint_count_mismatch(data_dir):
    with pytest.raises(ScenarioError, match="has 2 entries but three_link.xml has 3 joints"):
        ioc_mujoco.simulate(
            "default", duration=6.0, overrides={"plant.model": f"{data_dir}/three_link.xml"}
        )
