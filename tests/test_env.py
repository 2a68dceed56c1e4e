"""The Gymnasium environment: Gymnasium's own checker, and the same numbers and logs as
``simulate`` when the policy is the PD controller."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ioc_mujoco import api  # noqa: E402
from ioc_mujoco.env import ENV_ID, TrackingEnv  # noqa: E402
from ioc_mujoco.logs.mcap_read import read_log  # noqa: E402

RERUN = str(Path(sys.executable).with_name("rerun"))


def test_gymnasium_check_env_passes():
    env = gym.make(f"ioc_mujoco.env:{ENV_ID}", overrides=["duration=0.5"])
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_check_env_on_any_arm_with_noise():
    env = TrackingEnv(
        model="seven_joint_arm", overrides=["duration=0.5", "sensor.noise_std=[1e-4, 1e-3]"]
    )
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (28,) and env.action_space.shape == (7,)


def _pd(obs, kp, kd, lim):
    q, dq, qr, dqr = np.split(obs, 4)
    return np.clip(kp * (qr - q) + kd * (dqr - dq), -lim, lim)


def test_a_pd_policy_reproduces_simulate_and_its_logs(tmp_path):
    s = api.resolve("default", duration=1.5, overrides=["control.kind=pd"])
    ref = api.simulate(s, engine="python", out=tmp_path / "sim")
    env = TrackingEnv(s, out=tmp_path / "env", actions="torque")
    obs, info = env.reset()
    kp, kd, lim = np.array(s.control.kp), np.array(s.control.kd), env.action_space.high
    rewards, done = [], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(_pd(obs, kp, kd, lim))
        rewards.append(reward)
        done = terminated or truncated
    env.close()
    assert truncated and not terminated and info["step"] == s.steps
    a, b = read_log(tmp_path / "sim" / "run.mcap"), read_log(tmp_path / "env" / "run.mcap")
    np.testing.assert_array_equal(a.steps, b.steps)
    for key in ("q", "dq", "u", "q_ref"):
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key])
    e = ref.q[1:] - ref.q_ref[1:]
    de = ref.dq[1:] - ref.dq_ref[1:]
    np.testing.assert_allclose(rewards, -(e**2).sum(1) - 0.01 * (de**2).sum(1), rtol=1e-12)
    for check in (
        ["mcap", "check", str(tmp_path / "env" / "run.mcap")],
        ["rrd", "verify", str(tmp_path / "env" / "run.rrd")],
    ):
        assert subprocess.run([RERUN, *check], capture_output=True).returncode == 0


def test_seeded_resets_repeat_and_differ():
    env = TrackingEnv(overrides=["duration=0.2", "sensor.noise_std=[1e-3, 1e-2]"])
    runs = []
    for seed in (3, 3, 4):
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for _ in range(50):
            trace.append(env.step(np.zeros(2))[0])
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_a_diverging_episode_terminates():
    env = TrackingEnv(overrides=["duration=5", "plant.max_speed=2.0"], actions="torque")
    env.reset(seed=0)
    for _ in range(5000):
        _, _, terminated, truncated, _ = env.step(env.action_space.high)
        if terminated or truncated:
            break
    assert terminated and not truncated


def test_normalized_actions_are_fractions_of_the_torque_limits():
    norm = TrackingEnv(overrides=["duration=0.05"])
    raw = TrackingEnv(overrides=["duration=0.05"], actions="torque")
    assert (norm.action_space.low == -1).all() and (norm.action_space.high == 1).all()
    limit = raw.action_space.high
    np.testing.assert_array_equal(limit, [150.0, 15.0])
    a, b = norm.reset(seed=0)[0], raw.reset(seed=0)[0]
    for action in ([0.5, -0.25], [2.0, -3.0]):  # the second beyond the box: clipped to +-1
        a, b = norm.step(np.array(action))[0], raw.step(np.clip(action, -1, 1) * limit)[0]
        np.testing.assert_array_equal(a, b)
    with pytest.raises(Exception, match="needs a finite torque limit"):
        TrackingEnv(overrides=["plant.torque_limit=[inf, inf]"])
