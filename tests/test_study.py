"""The fair study on any arm: relative plant sets, spaces scaled by b, resumable tunes."""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("cmaes")

from ioc_mujoco import api, cli  # noqa: E402
from ioc_mujoco.tools import spaces, study, tuning  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VERTICAL = str(ROOT / "tests" / "data" / "arms" / "vertical.xml")
EXAMPLE = str(ROOT / "examples" / "sliding_mode.py")
SHORT = ["duration=6.0"]  # the objective's window is clipped to [5, 6] s: a test's seconds


@pytest.mark.parametrize("model", [None, "seven_joint_arm", VERTICAL])
def test_no_test_case_is_a_training_plant(model):
    proto = tuning.protocol(model=model)
    train = [sorted(v) for k, v in proto.training().items() if k != "nominal"]
    test = [sorted(c.overrides) for c in proto.test_set()]
    assert train and len(test) >= 14
    assert not [t for t in train if t in test]
    assert len({c.name for c in proto.test_set()}) == len(test)


def test_perturbations_are_relative_to_the_arm():
    proto = tuning.protocol(model="seven_joint_arm")
    m = mujoco.MjModel.from_xml_path(str(ROOT / "models" / "seven_joint_arm.xml"))
    mass = sum(m.body_mass[1:])  # every link moves (the base is the world)
    limits = np.array(proto.base.plant.torque_limit)
    assert proto.facts.mass == pytest.approx(mass)
    sets = dict(proto.training())
    assert sets["payload 10 % of the arm's mass"] == [f"plant.payload_mass={0.1 * mass:.6g}"]
    friction = json.loads(sets["Coulomb friction 2 % of the limits"][0].split("=", 1)[1])
    assert friction == pytest.approx(0.02 * limits, rel=1e-5)
    faster = {c.name: c for c in proto.test_set()}["faster references x 4"].overrides
    omegas = [r.omega for r in proto.base.reference]
    assert faster == tuple(f"reference.{i}.omega={4 * w:.6g}" for i, w in enumerate(omegas))
    # and a scaled plant is a heavier arm, also where the masses come from the geoms
    heavy = api.resolve(proto.base, overrides=["plant.mass_scale=1.3", "plant.inertia_scale=1.3"])
    from ioc_mujoco.plants.mujoco_arm import MujocoArm

    assert MujocoArm(heavy).model.body_mass[1:] == pytest.approx(1.3 * m.body_mass[1:])


def test_the_pelican_keeps_its_sets():
    proto = tuning.protocol()
    assert proto.pelican and proto.training() == tuning.TRAINING
    names = [c.name for c in proto.test_set()]
    assert names[0] == "nominal" and "Coulomb friction (Pelican)" in names
    assert tuning.protocol(model="two_link_planar").pelican


@pytest.mark.parametrize("kind", ["inverse_optimal", "pd", "pid", "computed_torque"])
@pytest.mark.parametrize("per_joint", [False, True])
def test_arm_start_is_the_derived_design(kind, per_joint):
    """The first trial on an arm reproduces derive.py's design: the space is scaled by b."""
    proto = tuning.protocol(model="seven_joint_arm", per_joint=per_joint)
    study_ = optuna.create_study()
    study_.enqueue_trial(proto.start(kind))
    trial = study_.ask()
    over = proto.space(kind, trial)
    assert len(trial.distributions) == proto.dimensions(kind)
    assert proto.dimensions(kind) == spaces.SHARED_DIMENSIONS[kind] + (
        spaces.PER_JOINT_DIMENSIONS[kind] * 7 if per_joint else 0
    )
    assert all(o.split("=")[0].split(".")[0] in ("control", "identifier") for o in over)
    s = api.resolve(proto.base, overrides=over)
    base = proto.base
    if kind == "inverse_optimal":
        assert np.allclose(s.identifier.w_fixed, base.identifier.w_fixed, rtol=1e-12)
        assert np.allclose(s.control.P, base.control.P, rtol=1e-9)
        assert np.allclose(s.control.K, base.control.K, rtol=1e-12)
    elif kind == "computed_torque":
        assert s.control.ct_bandwidth == base.control.ct_bandwidth
    else:
        assert np.allclose(s.control.kp, base.control.kp, rtol=1e-9)
        assert np.allclose(s.control.kd, base.control.kd, rtol=1e-9)
        if kind == "pid":
            assert np.allclose(s.control.ki, base.control.ki, rtol=1e-9)


def test_slotine_li_is_left_out_beyond_the_two_link_arm():
    proto = tuning.protocol(model=VERTICAL)
    assert "two-link" in proto.supports("slotine_li")
    assert tuning.protocol().supports("slotine_li") is None


class _Interrupting(tuning.Evaluator):
    """The real evaluator, interrupted (as by Ctrl-C) when its second batch starts."""

    calls = 0

    def __call__(self, *args, **kw):
        self.calls += 1
        if self.calls == 2:
            raise KeyboardInterrupt
        return super().__call__(*args, **kw)


def test_an_interrupted_tune_goes_on_from_its_journal_to_the_same_trials(tmp_path):
    proto = tuning.protocol(model=VERTICAL, sets=tuple(SHORT))
    args = dict(kind="pd", robust=False, trials=8, batch=4, progress=False, proto=proto)
    whole = tuning.tune(**args, journal=tmp_path / "a.log")
    with pytest.raises(KeyboardInterrupt):
        tuning.tune(**args, journal=tmp_path / "b.log", evaluator=_Interrupting())
    resumed = tuning.tune(**args, journal=tmp_path / "b.log")
    assert len(resumed.trials) == 8
    assert [t.params for t in resumed.trials] == [t.params for t in whole.trials]
    assert [t.value for t in resumed.trials] == [t.value for t in whole.trials]


def _main(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr()


def _tune_argv(kind: str, trials: int, out) -> list[str]:
    """A nominal tune of one kind on the vertical arm, 6 s runs, into ``out``."""
    return [
        "tune",
        "--model",
        VERTICAL,
        "--set",
        SHORT[0],
        "--kind",
        kind,
        "--tunings",
        "nominal",
        "--trials",
        str(trials),
        "--batch",
        str(trials),
        "--out",
        str(out),
    ]


def test_tune_refuses_a_folder_that_holds_a_tune(tmp_path, capsys):
    argv = _tune_argv("computed_torque", 2, tmp_path)
    assert _main(argv, capsys)[0] == 0
    code, out = _main(argv, capsys)
    assert code == 2 and "holds a tune already" in out.err and "Traceback" not in out.err
    assert (tmp_path / "tuned_ct.toml").exists()  # nothing already written is lost
    assert _main(argv + ["--resume"], capsys)[0] == 0
    assert _main(argv + ["--overwrite"], capsys)[0] == 0


def test_tune_a_users_class_on_any_arm_writes_its_winner(tmp_path, capsys):
    code, out = _main(_tune_argv(f"{EXAMPLE}:SlidingMode", 3, tmp_path), capsys)
    assert code == 0, out.err
    path = tmp_path / "tuned_slidingmode.toml"
    assert str(path) in out.out
    s = api.resolve(path)  # run --scenario takes it
    assert s.control.kind.endswith("sliding_mode.py:SlidingMode")
    assert set(s.control.params) == {"lam", "k", "kd", "width"}
    assert s.plant.model == VERTICAL and s.n_joints == 2


TINY_KINDS = ["inverse_optimal", "pd", "slotine_li"]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory) -> Path:
    """The tiny study on the vertical arm, 6 s runs: its report.md."""
    proto = tuning.protocol(model=VERTICAL, sets=tuple(SHORT))
    out = tmp_path_factory.mktemp("study") / "a"
    return study.run_study(proto, out, "tiny", kinds=TINY_KINDS, progress=False)


@pytest.mark.slow  # a second study
def test_a_tiny_study_writes_its_files_and_repeats_them(tiny_study, tmp_path):
    proto = tuning.protocol(model=VERTICAL, sets=tuple(SHORT))
    a = tiny_study
    b = study.run_study(proto, tmp_path / "b", "tiny", kinds=TINY_KINDS, progress=False)
    names = [
        "report.md",
        "results.csv",
        "test_set.png",
        "convergence.png",
        "scenarios/tuned.toml",
        "scenarios/tuned_robust.toml",
        "scenarios/tuned_pd.toml",
        "scenarios/tuned_pd_robust.toml",
    ]
    for name in names:
        assert (a.parent / name).read_bytes() == (b.parent / name).read_bytes(), name
    assert json.loads((a.parent / "timings.json").read_text())["total"] > 0
    text = a.read_text()
    assert "## Verdict" in text and "Slotine-Li is left out" in text
    assert "## Paired tests" in text and "| neural (robust) – PD (robust) | " in text
    assert "![best objective so far against trials](convergence.png)" in text
    rows = (a.parent / "results.csv").read_text().splitlines()
    cases = proto.test_set()
    assert len(rows) == 1 + 5 * sum(len(c.seeds) for c in cases)  # start + 2 kinds x 2 tunings
    s = api.resolve(a.parent / "scenarios" / "tuned_pd_robust.toml")
    assert s.control.kind == "pd"
    # the report's figures are the CSV's: the nominal PD's nominal case
    table = study.table(study.read_rows(a.parent / "results.csv"))
    assert f"| nominal | {study._fmt(table['neural (start)', 'nominal'])} |" in text


@pytest.mark.slow  # a study (the other tiny-study test shares it)
def test_a_tiny_study_reports_the_window_of_its_runs(tiny_study):
    """duration=6.0 clips the evaluation window [5, 20] s to [5, 6] s: the report, the figure's
    axis and the winners' headers say so."""
    text = tiny_study.read_text()
    assert "[5, 20]" not in text
    # objective, tuning note, both test-set tables, convergence
    assert text.count("over [5, 6] s") == 5
    for path in sorted((tiny_study.parent / "scenarios").glob("*.toml")):
        head = path.read_text().splitlines()[1]
        assert "RMS error over [5, 6] s =" in head, path.name
    assert tuning.protocol().window == "[5, 20] s"  # the default run's own window


def test_run_model_starts_from_the_searched_design():
    """derive.py's default neural design (deadbeat, fast EKF, w'2 = 2 b) against the bandwidth
    design (--bandwidth 20) on the seven-joint arm: 0.070 against 69.8 mrad, worst joint."""
    worst = {}
    for bw in (None, 20.0):
        s = api.resolve(model="seven_joint_arm", bandwidth=bw)
        summary = api.simulate(s, keep="none").summary
        worst[bw] = max(summary["rms_error_rad"])
        assert not summary["diverged"]
    assert worst[None] < 1e-4 < 1e-2 < worst[20.0]


@pytest.mark.slow  # a Dask cluster; tests/test_sweep_faults.py's [dask] is the fast one
def test_a_tune_on_dask_gives_the_local_trials():
    pytest.importorskip("distributed")
    proto = tuning.protocol(model=VERTICAL, sets=tuple(SHORT))
    args = dict(kind="computed_torque", robust=False, trials=4, batch=4, progress=False)
    local = tuning.tune(**args, proto=proto)
    ev = tuning.Evaluator("dask", workers=2)
    try:
        remote = tuning.tune(**args, proto=proto, evaluator=ev)
    finally:
        ev.close()
    assert [t.value for t in remote.trials] == [t.value for t in local.trials]


def test_a_searchs_convergence_is_its_last_quarters_gain():
    from types import SimpleNamespace

    from ioc_mujoco.tools.study import protocol as sp

    def search(values):
        return SimpleNamespace(trials=[SimpleNamespace(value=v) for v in values])

    c = sp.convergence(search([-2.0, -3.0, -2.5, -3.5, -3.2, -4.0, -3.9, -4.004]))
    assert c["trials"] == 8 and c["first"] == -2.0
    assert c["three_quarters"] == -4.0 and c["best"] == -4.004  # best of the first 6, of all 8
    assert c["gain"] == pytest.approx(0.004) and c["plateau"]
    moving = sp.convergence(search([-1.0, -1.5, -2.0, -3.0]))
    assert moving["three_quarters"] == -2.0 and moving["gain"] == pytest.approx(1.0)
    assert not moving["plateau"]
    assert sp.convergence(search([None, None]))["trials"] == 0
