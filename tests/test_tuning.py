"""The tuning protocol: repeatable, model-free, and disjoint from the test set."""

import tomllib
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

import ioc_mujoco  # noqa: E402
from ioc_mujoco.tools import tuning  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# cmaes's repeat is fast in tests/test_study.py (an interrupted tune resumed to the same trials)
@pytest.mark.parametrize("sampler", [pytest.param("cmaes", marks=pytest.mark.slow), "tpe"])
def test_a_rerun_with_the_same_seed_repeats_exactly(sampler):
    a = tuning.tune("pd", robust=False, trials=8, batch=4, sampler=sampler, progress=False)
    b = tuning.tune(
        "pd", robust=False, trials=8, batch=4, sampler=sampler, progress=False, threads=1
    )
    assert [t.params for t in a.trials] == [t.params for t in b.trials]
    assert [t.value for t in a.trials] == [t.value for t in b.trials]
    assert a.trials[0].params == tuning.START["pd"]  # every search starts from the shipped gains


@pytest.mark.parametrize("kind", tuning.KINDS)
def test_search_spaces_touch_no_plant_field(kind):
    trial = optuna.trial.FixedTrial(tuning.START[kind])
    overrides = tuning.space(kind, trial)
    assert all(o.split("=")[0].split(".")[0] in ("control", "identifier") for o in overrides)
    ioc_mujoco.load("default", overrides)  # and the start is a valid scenario


def test_neural_space_spans_decades_around_both_input_gains():
    """w'2 from 1e-4 to 1e2: well below and above b = 0.0031 and 0.087, without reading b."""
    study = optuna.create_study()
    trial = study.ask()
    tuning.space("inverse_optimal", trial)
    for j in (1, 2):
        d = trial.distributions[f"w2_{j}"]
        assert (d.low, d.high, d.log) == (1e-4, 1e2, True)
        assert trial.distributions[f"x_{j}"].high >= 100  # far past the old box's x < 2
    assert {"law", "rho_1", "k_1", "P0_1", "Q_1", "R_1", "eta1_1", "eta2_1", "beta_1"} <= set(
        trial.distributions
    )


def test_training_plants_are_not_test_cases():
    spec = tomllib.loads((ROOT / "studies" / "test_set.toml").read_text())
    test_sets = [sorted(c.get("set", [])) for c in spec["case"]]
    for name, sets in tuning.TRAINING.items():
        if name != "nominal":
            assert sorted(sets) not in test_sets, name


def test_written_scenario_is_the_best_trial(tmp_path, monkeypatch):
    monkeypatch.setattr(tuning.report, "scenarios_dir", lambda: tmp_path)
    study = tuning.tune("computed_torque", robust=False, trials=4, batch=4, progress=False)
    path = tuning.write_scenario("computed_torque", False, study, 4, 0, "cmaes")
    written = ioc_mujoco.load(str(path))
    best = ioc_mujoco.load("default", study.best_trial.user_attrs["overrides"])
    assert written.control == best.control and written.identifier == best.identifier
    assert written.name == "tuned_ct" and written.plant == best.plant
