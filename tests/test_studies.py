"""Perturbations reach the compiled model; baselines; sweeps (resume, failures, executors)."""

import csv
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco.plants.mujoco_arm import MujocoArm

CLI = [sys.executable, "-m", "ioc_mujoco"]


def _arm(*overrides):
    return MujocoArm(ioc_mujoco.load("default", list(overrides))).model


NOMINAL = _arm()


def test_payload_shows_in_total_mass_and_in_the_attached_model(tmp_path):
    m = _arm("plant.payload_mass=0.5")
    assert mujoco.mj_getTotalmass(m) == pytest.approx(mujoco.mj_getTotalmass(NOMINAL) + 0.5)
    # at the tip: the mass moment about joint 2 grows by 0.5 kg x 0.26 m
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(m, d, M)
    d0 = mujoco.MjData(NOMINAL)
    mujoco.mj_forward(NOMINAL, d0)
    M0 = np.zeros((2, 2))
    mujoco.mj_fullM(NOMINAL, d0, M0)
    assert M[1, 1] - M0[1, 1] == pytest.approx(0.5 * 0.26**2, rel=1e-6)
    ioc_mujoco.simulate(
        "default", overrides=["plant.payload_mass=0.5"], duration=6.0, out=tmp_path, rrd=False
    )
    from ioc_mujoco.logs.mcap_read import read_log

    logged = mujoco.MjModel.from_xml_string(read_log(tmp_path / "run.mcap").model_xml)
    assert mujoco.mj_getTotalmass(logged) == pytest.approx(mujoco.mj_getTotalmass(m))


def test_mass_inertia_damping_friction_reach_the_model():
    m = _arm(
        "plant.mass_scale=[1.3, 0.7]",
        "plant.inertia_scale=2.0",
        "plant.damping_scale=0.5",
        "plant.coulomb_friction=[7.17, 1.734]",
    )
    np.testing.assert_allclose(m.body_mass[1:], NOMINAL.body_mass[1:] * [1.3, 0.7])
    np.testing.assert_allclose(m.body_inertia[1:], NOMINAL.body_inertia[1:] * 2.0)
    np.testing.assert_allclose(m.dof_damping, NOMINAL.dof_damping * 0.5)
    np.testing.assert_allclose(m.dof_frictionloss, [7.17, 1.734])


def test_torque_limit_reaches_the_actuators():
    m = _arm("plant.torque_limit=[50.0, 5.0]")
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-50, 50], [-5, 5]])


def test_sensor_noise_is_seeded_and_only_in_the_measurement():
    ov = ["sensor.noise_std=[1.0e-3, 1.0e-2]"]
    a = ioc_mujoco.simulate("default", overrides=ov, duration=6.0, seed=1)
    b = ioc_mujoco.simulate("default", overrides=ov, duration=6.0, seed=1)
    c = ioc_mujoco.simulate("default", overrides=ov, duration=6.0, seed=2)
    clean = ioc_mujoco.simulate("default", duration=6.0)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q, c.q) and not np.array_equal(a.q, clean.q)
    # the identification error is measured - prediction: its spread shows the noise level
    assert 0.5e-3 < np.std(a.ident_error[3000:, 0, 0]) < 5e-3


def test_disturbance_is_a_joint_torque_over_its_window():
    ov = [
        "controller.kind=pd",
        "disturbance.kind=step",
        "disturbance.torque=[30.0, 0.0]",
        "disturbance.t0=8.0",
        "disturbance.duration=1.0",
    ]
    r = ioc_mujoco.simulate("default", overrides=ov, duration=12.0)
    base = ioc_mujoco.simulate("default", overrides=ov[:1], duration=12.0)
    k0 = 8000
    np.testing.assert_array_equal(r.q[: k0 + 1], base.q[: k0 + 1])  # nothing before t0
    # PD in steady state: the extra torque is balanced by kp * error (N m / (N m/rad))
    s = ioc_mujoco.load("default", ov)
    shift = r.u[k0 + 900, 0] - base.u[k0 + 900, 0]
    assert shift == pytest.approx(-30.0, abs=1.5) and s.control.kp[0] > 0


def test_computed_torque_with_the_exact_model_tracks_to_1e_5():
    r = ioc_mujoco.simulate("default", overrides=["controller.kind=computed_torque"])
    assert max(r.summary["max_abs_error_rad"]) < 1e-5
    assert r.xhat is None  # no identifier, no identifier's columns


def test_computed_torque_suffers_from_a_payload_pd_with_known_steady_state():
    ct = ioc_mujoco.simulate(
        "default", overrides=["controller.kind=computed_torque", "plant.payload_mass=2.0"]
    )
    assert max(ct.summary["rms_error_rad"]) > 1e-3  # its nominal model is now wrong
    # PD on a constant reference, no gravity: it settles exactly on the reference
    hold = "reference=[{kind='constant', value=0.3}, {kind='constant', value=-0.2}]"
    pd = ioc_mujoco.simulate(
        "default", overrides=["controller.kind=pd", hold, "evaluation.window=[15.0, inf]"]
    )
    np.testing.assert_allclose(pd.q[-1], [0.3, -0.2], atol=1e-9)


SPEC = """
name = "small"
scenario = "default"
duration = 6.0
seeds = [0]
[controllers]
io = {{ scenario = "default" }}
pd = {{ scenario = "default", set = ["controller.kind=pd"] }}
[[case]]
name = "nominal"
[[case]]
name = "payload"
set = ["plant.payload_mass=1.0"]
[[case]]
name = "broken"
set = ["{broken}"]
[[case]]
name = "diverges"
set = ["control.P.0=[[0.2, 0.1], [0.1, 0.2]]", "control.K.0=[[90.0, 0.0], [0.0, 1.0]]"]
"""


BAD = """
class Bad:
    def reset(self, arm):
        pass
    def __call__(self, t, q, dq, q_ref, dq_ref):
        raise ArithmeticError("my law fails at once")
"""


def _broken(tmp_path) -> str:
    """A case that fails while it runs (a bad field fails before any run: see
    tests/test_sweep_faults.py)."""
    (tmp_path / "bad.py").write_text(BAD)
    return f"control.kind={tmp_path / 'bad.py'}:Bad"


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_sweep_records_failures_and_resumes(tmp_path):
    from ioc_mujoco.tools.sweep import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(broken=_broken(tmp_path)))
    out = tmp_path / "out"
    rows = _rows(sweep(spec, out, workers=2, progress=False))
    assert len(rows) == 8 and (out / "results.png").exists()
    status = {(r["controller"], r["case"]): r["status"] for r in rows}
    assert status[("io", "broken")] == "error" and status[("io", "diverges")] == "diverged"
    assert status[("pd", "nominal")] == "ok" and status[("io", "payload")] == "ok"
    broken = next(r for r in rows if r["case"] == "broken")
    assert broken["error"].startswith("ControllerError: controller Bad: raised ArithmeticError")
    # resume: a second call runs nothing and gives the same file
    before = (out / "results.csv").read_text()
    from ioc_mujoco.tools.sweep import executors as sweep_mod  # where the runs are made

    calls = []
    original = sweep_mod.run_one
    sweep_mod.run_one = lambda run, logs=None: calls.append(run) or original(run, logs)
    try:
        sweep(spec, out, workers=1, progress=False, resume=True)
    finally:
        sweep_mod.run_one = original
    assert calls == [] and (out / "results.csv").read_text() == before
    # an interrupted sweep: drop two finished rows, they are the only ones redone
    lines = before.splitlines()
    (out / "results.csv").write_text("\n".join(lines[:-2]) + "\n")
    sweep_mod.run_one = lambda run, logs=None: calls.append(run) or original(run, logs)
    try:
        sweep(spec, out, workers=1, progress=False, resume=True)
    finally:
        sweep_mod.run_one = original
    assert len(calls) == 2 and (out / "results.csv").read_text() == before


def test_a_sweep_runs_a_batched_class_in_lockstep(tmp_path, monkeypatch):
    """The sweep half of tests/test_lockstep.py's slow test, with 0.2 s runs."""
    from pathlib import Path

    from ioc_mujoco import api, batch
    from ioc_mujoco.tools.sweep import sweep

    example = Path(__file__).resolve().parents[1] / "examples" / "batched_sliding_mode.py"
    batched = f"{example}:BatchedSlidingMode"
    calls = []
    real = batch.run_batched
    monkeypatch.setattr(
        batch, "run_batched", lambda arms, *a, **k: calls.append(arms.B) or real(arms, *a, **k)
    )
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
duration = 0.2
seeds = [1, 2, 3]
[controllers.smc]
set = ['control.kind="{batched}"', "sensor.noise_std=[1e-4, 1e-3]"]
[controllers.stiff]
set = ['control.kind="{batched}"', "control.params={{lam = 40.0}}"]
""")
    rows = _rows(sweep(spec, tmp_path / "out", workers=2, progress=False))
    assert sorted(calls) == [3, 3]  # one lockstep batch per controller's params
    for row in rows:
        over = [o for o in row["overrides"].split("; ") if o]
        single = api.simulate(
            api.resolve("default", duration=0.2, seed=int(row["seed"]), overrides=[*over]),
            keep="none",
        )
        assert float(row["rms_error_rad_1"]) == single.summary["rms_error_rad"][0], row


@pytest.mark.slow  # a Dask cluster; tests/test_sweep_faults.py's [dask] is the fast one
def test_sweep_on_a_local_dask_cluster_gives_the_same_results(tmp_path):
    pytest.importorskip("distributed")
    from ioc_mujoco.tools.sweep import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(broken=_broken(tmp_path)))
    local = sweep(spec, tmp_path / "local", workers=2, progress=False).read_text()
    dask = sweep(spec, tmp_path / "dask", executor="dask", workers=2, progress=False).read_text()
    assert dask == local


def test_sweep_cli_bad_spec_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("nonsense = 1\n")
    done = subprocess.run(
        CLI + ["sweep", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True
    )
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1


def test_sweep_keeps_each_runs_logs_on_request(tmp_path):
    from ioc_mujoco.tools.sweep import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text(
        'scenario = "default"\nduration = 6.0\n[grid]\n"plant.payload_mass" = [0.0, 1.0]\n'
    )
    rows = _rows(sweep(spec, tmp_path / "out", workers=1, logs=True, progress=False))
    assert [r["case"] for r in rows] == ["plant.payload_mass=0.0", "plant.payload_mass=1.0"]
    for r in rows:
        assert (tmp_path / "out" / "runs" / r["run_id"] / "run.mcap").exists()
    assert float(rows[1]["rms_error_rad_2"]) != float(rows[0]["rms_error_rad_2"])


RESULTS = """\
index,run_id,controller,case,seed,overrides,status,error,rms_error_rad_1,rms_error_rad_2,max_abs_torque_nm_1,max_abs_torque_nm_2,settling_time_s_1,settling_time_s_2
0,a,pd,nominal,0,,ok,,0.001,0.002,10.0,1.0,0.5,
1,b,pd,nominal,1,,ok,,0.003,0.002,12.0,1.5,0.4,0.6
2,c,pd robust,nominal,0,,ok,,0.0005,0.0001,9.0,1.0,0.3,0.3
3,d,pd robust,nominal,1,,diverged,,,,,,,
4,e,pd,noise,0,,ok,,0.004,0.005,11.0,1.2,,
5,f,pd robust,noise,0,,ok,,0.0006,0.0002,9.5,1.1,1.0,1.1
"""  # noqa: E501


def test_table_prints_a_sweeps_results(tmp_path, capsys):
    from ioc_mujoco import cli

    path = tmp_path / "results.csv"
    path.write_text(RESULTS)
    assert cli.main(["table", str(path), "--figure", str(tmp_path / "fig.png")]) == 0
    out = capsys.readouterr().out
    assert "| nominal | pd | 2 (1–3) | 2 | 11 (10–12) / 1.25 (1–1.5) | no |" in out
    assert "| nominal | pd robust | 0.5 | 0.1 | 9 / 1 | **yes, 1 of 2** |" in out
    assert (tmp_path / "fig.png").stat().st_size > 0
    assert cli.main(["table", "--startup", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| pd | 0.50 / never s; 10 / 1 N m |" in out
    assert cli.main(["table", "--matrix", "robust", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| nominal | **D 1/2** |" in out and "| noise | 0.6 / 0.2 |" in out


def test_table_refuses_what_is_not_a_sweeps_results_in_one_line(tmp_path, capsys):
    from ioc_mujoco import cli

    study = tmp_path / "study.csv"
    study.write_text("arm,controller,kind,tuning,case,seed,status,worst_rms_mrad\n")
    for argv in (["table", str(tmp_path / "none.csv")], ["table", str(study)]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("ioc-mujoco: table: ") and len(err.strip().splitlines()) == 1
