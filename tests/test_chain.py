"""The signal chain's stages (run/chain.py, kernel/engine.c), each against an independent
computation, and C against Python bit for bit with every stage on."""

import math
import subprocess
import sys

import numpy as np
import pytest

from ioc_mujoco import api, batch
from ioc_mujoco.plants import make_plant
from ioc_mujoco.run.chain import motor_limits
from ioc_mujoco.run.engine import make_engine
from ioc_mujoco.run.rows import RowLayout

T = 1e-3
ENGINES = ["c", "python"]
LAB_TWICE = ["chain=lab", "chain.command_delay=2"]


def open_loop(sets, torques, engine="c", scenario="default"):
    """The arm driven by fixed torques (B = 1, the caller's), through the chain ``sets``:
    the rows' arrays of the periods driven."""
    s = api.resolve(scenario, duration=1.0, overrides=["reference_blend=0.0", *sets])
    plant = make_plant(s)
    layout = RowLayout.of(s.n_joints, chain=True)
    arms = make_engine([plant], [s], None, layout, engine)
    arms.restart(0)
    arms.sense(0, 1)
    for u in torques:
        arms.u[0] = u
        arms.period()
    rows = arms.buf[0][: len(torques)]
    arms.close()
    return layout.arrays(rows)


def torques(steps=300, seed=0, scale=(20.0, 2.0)):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0.0, 1.0, (steps, 2)), axis=0) * np.array(scale) / 10


@pytest.mark.parametrize("engine", ENGINES)
def test_the_encoder_reads_the_last_count_passed(engine):
    a = open_loop(["chain.encoder_counts=1000", "chain.encoder_gear=4"], torques(), engine)
    step = 2 * math.pi / 4000
    counts = np.floor(a["q"] / step)
    assert np.array_equal(a["q_meas"], counts * step)
    assert np.all((a["q"] - a["q_meas"] >= 0) & (a["q"] - a["q_meas"] < step))
    assert np.array_equal(a["dq_meas"], a["dq"])  # the speed stays the true one
    assert len(np.unique(a["q_meas"][:, 0])) > 20  # the arm moved over many counts


@pytest.mark.parametrize("engine", ENGINES)
def test_backlash_is_a_dead_band_between_joint_and_motor(engine):
    """A motor-side reading through a gap of width b: it stays put while the joint turns
    within the gap, and trails the joint by b/2 once it pushes on either side."""
    b = 0.02
    u = np.vstack([np.tile([8.0, 1.0], (60, 1)), np.tile([-8.0, -1.0], (140, 1))])
    a = open_loop([f"chain.backlash={b}"], u, engine)
    q, m = a["q"], a["q_meas"]
    want, motor = [], q[0].copy()  # the play operator, written out
    for x in q:
        motor = np.where(
            x - b / 2 > motor, x - b / 2, np.where(x + b / 2 < motor, x + b / 2, motor)
        )
        want.append(motor)
    assert np.array_equal(m, np.array(want))
    assert np.all(np.abs(q - m) <= b / 2 + 1e-15)
    turn = np.argmax(a["dq"][60:, 0] < 0) + 60  # the joint reverses: the reading holds still
    assert np.ptp(m[turn : turn + 3, 0]) == 0.0 and np.ptp(q[turn : turn + 3, 0]) > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_a_measurement_delay_is_an_exact_shift(engine):
    ideal = open_loop(["chain.drive_bandwidth=1e9"], torques(), engine)  # chain columns on
    late = open_loop(["chain.sensor_delay=3"], torques(), engine)
    assert np.array_equal(late["q"], ideal["q"])  # open loop: the plant does not care
    assert np.array_equal(late["q_meas"][3:], late["q"][:-3])
    assert np.array_equal(late["dq_meas"][3:], late["dq"][:-3])
    assert np.array_equal(late["q_meas"][:3], np.repeat(late["q"][:1], 3, axis=0))


@pytest.mark.parametrize("engine", ENGINES)
def test_a_command_delay_is_an_exact_shift(engine):
    u = torques()
    a = open_loop(["chain.command_delay=2"], u, engine)
    assert np.array_equal(a["u"], u)
    assert np.array_equal(a["u_applied"][2:], u[:-2])
    assert np.array_equal(a["u_applied"][:2], np.zeros((2, 2)))
    shifted = open_loop(["chain.drive_bandwidth=1e9"], np.vstack([np.zeros((2, 2)), u[:-2]]))
    assert np.allclose(a["q"], shifted["q"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_the_drives_gain_scales_the_command(engine):
    u = torques(100)
    a = open_loop(["chain.torque_gain=[0.5, 1.5]", "chain.command_delay=1"], u, engine)
    assert np.array_equal(a["u_applied"][1:], u[:-1] * [0.5, 1.5])


@pytest.mark.parametrize("engine", ENGINES)
def test_the_drive_is_a_first_order_lag(engine):
    bandwidth = 50.0
    u = np.tile([10.0, -1.0], (200, 1))
    a = open_loop([f"chain.drive_bandwidth={bandwidth}"], u, engine)
    k = np.arange(1, 201)[:, None]
    closed_form = u * (1.0 - np.exp(-2 * math.pi * bandwidth * T * k))  # a step's response
    assert np.allclose(a["u_applied"], closed_form, rtol=1e-12, atol=1e-13)
    tau = 1.0 / (2 * math.pi * bandwidth)  # 99.3 % of the step after five time constants
    assert a["u_applied"][int(5 * tau / T) - 1, 0] == pytest.approx(
        10 * (1 - math.exp(-5)), rel=0.02
    )


@pytest.mark.parametrize("engine", ENGINES)
def test_the_torque_rate_is_limited(engine):
    u = np.tile([10.0, -1.0], (50, 1))
    a = open_loop(["chain.torque_rate=[2000.0, 100.0]"], u, engine)
    ramp = np.minimum(np.arange(1, 51)[:, None] * np.array([2.0, 0.1]), [10.0, 1.0])
    assert np.allclose(a["u_applied"], ramp * [1, -1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_the_dc_motor_follows_its_torque_speed_line(engine):
    """The hobby servo's motor (chains/hobby_servo.toml) at full command: the applied torque
    is the command while the motor can give it, then (k/R)(V - k w) at the joint's speed w."""
    k, r, v = 1.879, 15.03, 12.0
    sets = ["plant.torque_limit=[1.5, 1.5]", "chain=hobby_servo", "chain.sensor_delay=0"]
    sets += ["chain.command_delay=0"]
    u = np.tile([1.5, -1.5], (400, 1))
    a = open_loop(sets, u, engine)
    w = a["dq"]
    line = np.where(u > 0, k / r * (v - k * w), k / r * (-v - k * w))
    want = np.where(u > 0, np.minimum(u, line), np.maximum(u, line))
    assert np.allclose(a["u_applied"], want, rtol=0, atol=1e-12)
    assert a["u_applied"][0, 0] == 1.5  # at rest: the stall torque is 1.5002 N m
    assert np.abs(w[-1]).min() > 0.5 and (np.abs(a["u_applied"][-1]) < 1.4).all()  # it falls


def test_the_motors_current_limit_caps_its_line():
    k, r, v, i = 1.879, 15.03, 12.0, 0.5
    assert motor_limits(k, r, v, i, 0.0) == (-k * i, k * i)  # at rest: the current binds
    lo, hi = motor_limits(k, r, v, i, 5.0)  # at 5 rad/s the back-EMF, 9.4 V, leaves 2.6 V
    assert hi == pytest.approx(k / r * (v - 5 * k)) and hi < k * i and lo == -k * i
    assert motor_limits(k, r, v, math.inf, 12.0 / k)[1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_speeds_by_difference_and_filter(engine):
    u = torques()
    sets = ["chain.encoder_counts=100000"]
    diff = open_loop([*sets, "chain.velocity=difference"], u, engine)
    q = diff["q_meas"]
    assert np.array_equal(diff["dq_meas"][1:], (q[1:] - q[:-1]) / T)
    assert np.array_equal(diff["dq_meas"][0], [0.0, 0.0])
    filt = open_loop([*sets, "chain.velocity=filtered", "chain.velocity_cutoff=30.0"], u, engine)
    alpha = 1 - math.exp(-2 * math.pi * 30.0 * T)
    want, v = [], np.zeros(2)
    for d in np.vstack([[0.0, 0.0], (q[1:] - q[:-1]) / T]):
        v = v + alpha * (d - v)
        want.append(v)
    assert np.allclose(filt["dq_meas"], want, rtol=1e-12, atol=1e-9)


def test_the_ideal_chain_changes_no_bit():
    a = api.simulate(api.resolve("tuned_pd", duration=0.5))
    b = api.simulate(api.resolve("tuned_pd", duration=0.5, overrides=["chain=ideal"]))
    assert b.q_meas is None and b.u_applied is None  # no chain columns
    for name in ("q", "dq", "u"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
    assert "chain" not in b.summary and "chain" not in b.scenario.to_dict()


@pytest.mark.parametrize("scenario", ["default", "tuned_pd", "tuned_pid", "tuned_ct", "tuned_sl"])
@pytest.mark.parametrize("sets", [["chain=lab"], LAB_TWICE])
def test_c_equals_python_with_the_lab_chain(scenario, sets):
    runs = [
        api.simulate(api.resolve(scenario, duration=0.6, overrides=sets), engine=e) for e in ENGINES
    ]
    for name in ("q", "dq", "u", "q_meas", "dq_meas", "u_applied"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name), equal_nan=True)
    assert runs[0].summary["chain"]["name"] == "lab"


@pytest.mark.parametrize("kind", ["inverse_optimal", "pd", "pid", "computed_torque"])
def test_c_equals_python_with_the_lab_chain_on_seven_joints(kind):
    s = api.resolve(
        model="seven_joint_arm", duration=0.4, overrides=[f"control.kind={kind}", "chain=lab"]
    )
    runs = [api.simulate(s, engine=e) for e in ENGINES]
    for name in ("q", "u", "q_meas", "u_applied"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name), equal_nan=True)


class BatchedPD:
    """A batched PD in the controller protocol: B arms per call, on what they measure."""

    batched = True

    def reset(self, arms) -> None:
        pass

    def __call__(self, t, q, dq, q_ref, dq_ref):
        return 400.0 * (q_ref - q) + 40.0 * (dq_ref - dq)


def test_a_batched_users_controller_reads_the_chain():
    s = api.resolve("default", duration=0.5, overrides=["chain=lab", "control.kind=pd"])
    lock = batch.simulate_batch([s, s], controller=BatchedPD())
    single = api.simulate(s, controller=BatchedPD(), engine="python")
    for r in lock:
        assert np.array_equal(r.q, single.q)
        assert np.array_equal(r.u_applied, single.u_applied, equal_nan=True)


@pytest.mark.parametrize(
    "sets, says",
    [
        (["chain.command_delay=-1"], "chain.command_delay: must be >= 0"),
        (["chain.encoder_counts=0"], "chain.encoder_counts: must be > 0"),
        (["chain.drive_bandwidth=0"], "chain.drive_bandwidth: must be > 0"),
        (["chain=hobby_servo"], "cannot reach its torque limit"),
        (["chain=no_such_chain"], "no shipped chain named 'no_such_chain'"),
        (["chain.velocity=guess"], "chain.velocity: must be one of true, difference, filtered"),
    ],
)
def test_bad_chain_values_are_one_line_and_exit_2(sets, says, tmp_path):
    cmd = [sys.executable, "-m", "ioc_mujoco", "run", "--duration", "0.1", "--out", str(tmp_path)]
    for item in sets:
        cmd += ["--set", item]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], done.stderr


def test_the_chain_flag_and_a_scenario_table_name_the_same_chain(tmp_path):
    scenario = tmp_path / "lab.toml"
    scenario.write_text('base = "tuned_pd"\n[chain]\nbase = "lab"\ncommand_delay = 2\n')
    a = api.resolve(scenario, duration=0.2)
    b = api.resolve("tuned_pd", duration=0.2, overrides=LAB_TWICE)
    assert a.chain == b.chain and a.chain.command_delay == 2 and a.chain.name == "lab"


def test_the_margins_bisections_find_a_known_threshold():
    from ioc_mujoco.tools import margins

    assert margins._largest_int(lambda d: d <= 37, 64) == 37
    assert margins._largest_int(lambda d: True, 64) == 64
    assert margins._smallest_int(lambda e: e >= 11, 4, 30) == 11
    assert margins._smallest_int(lambda e: False, 4, 30) is None
    lo = margins._bisect_log(lambda g: g >= 0.3, 1.0, 1e-3)
    assert 0.3 <= lo < 0.3 * 1.001
    assert margins._bisect_log(lambda g: g <= 20.0, 1.0, 1e3) == pytest.approx(20.0, rel=1e-3)


def test_margins_of_a_tuned_pid(capsys):
    from ioc_mujoco import cli

    assert cli.main(["margins", "--scenario", "tuned_pid", "--duration", "6"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| tuned_pid |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "pid" and int(cells[3]) >= 0
    lo, hi = (float(x) for x in cells[4].strip("[]").split(","))
    assert 0 < lo < 1 < hi
    assert "Tracks: no divergence" in out


def test_the_envs_observe_what_the_chain_measures():
    pytest.importorskip("gymnasium")
    from ioc_mujoco.env import TrackingEnv, TrackingVectorEnv

    sets = ["chain.encoder_counts=1000", "chain.sensor_delay=1"]
    s = api.resolve("default", duration=0.2, overrides=sets)
    env = TrackingEnv(s, actions="torque")
    obs, _ = env.reset(seed=0)
    step = 2 * math.pi / 1000
    seen = [obs]
    for _ in range(20):
        obs, *_ = env.step(np.array([20.0, -2.0]))
        seen.append(obs)
    q = np.array(seen)[:, :2]
    assert np.allclose(q / step, np.round(q / step), rtol=0, atol=1e-9)  # counts, not angles
    truth = env.arms.state[0, :2]
    assert not np.array_equal(q[-1], truth)  # a period old, and quantized
    vec = TrackingVectorEnv(2, s, actions="torque")
    vobs, _ = vec.reset(seed=0)
    for _ in range(20):
        vobs, *_ = vec.step(np.tile([20.0, -2.0], (2, 1)))
    assert np.array_equal(vobs[0], seen[-1]) and np.array_equal(vobs[1], seen[-1])
    env.close()
    vec.close()
