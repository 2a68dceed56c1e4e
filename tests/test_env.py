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


# ------------------------------------------------ past the episode's end, and the env's folder


def _hashes(root: Path) -> dict[str, str]:
    import hashlib

    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


@pytest.mark.parametrize("plant", ["mujoco", "euler"])  # the C engine, the Python engine
def test_step_after_truncation_needs_a_reset(plant):
    from ioc_mujoco.env import ResetNeeded

    env = TrackingEnv(overrides=["duration=0.005", f"plant.kind={plant!r}"])
    with pytest.raises(ResetNeeded, match=r"^TrackingEnv: call reset\(\) before step\(\)$"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    flags = [env.step(np.zeros(2))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    for _ in range(2):  # every further step, not only the first
        with pytest.raises(ResetNeeded, match="the episode has ended"):
            env.step(np.zeros(2))
    assert issubclass(ResetNeeded, RuntimeError) and issubclass(ResetNeeded, gym.error.ResetNeeded)
    env.reset(seed=0)  # a reset starts the next episode
    assert env.step(np.zeros(2))[4]["step"] == 1


def test_step_after_termination_needs_a_reset():
    from ioc_mujoco.env import ResetNeeded

    env = TrackingEnv(overrides=["duration=1"], actions="torque")
    env.reset(seed=0)
    _, reward, terminated, truncated, _ = env.step(np.array([np.nan, 0.0]))
    assert (terminated, truncated, reward) == (True, False, -1e12)
    with pytest.raises(ResetNeeded, match="terminated or truncated"):
        env.step(np.zeros(2))
    env.reset()
    assert env.step(np.zeros(2))[2:4] == (False, False)


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_the_vector_env_autoresets_past_truncation_and_termination(mode):
    from ioc_mujoco.env import TrackingVectorEnv

    B, steps = 3, 4  # episodes of 4 steps, stepped through 5 of them
    envs = TrackingVectorEnv(
        B, overrides=[f"duration={steps * 0.001}"], actions="torque", autoreset_mode=mode
    )
    envs.reset(seed=0)
    truncations = np.zeros(B, int)
    seen = []
    for k in range(5 * (steps + 1)):
        actions = np.zeros((B, 2))
        if k == 1:
            actions[2] = np.nan  # env 2 terminates at its second step
        _, rewards, terminated, truncated, info = envs.step(actions)
        truncations += truncated
        seen.append(info["step"].copy())
        if k == 1:
            assert terminated.tolist() == [False, False, True] and rewards[2] == -1e12
    assert np.isfinite(envs.step(np.zeros((B, 2)))[1]).all()
    if mode == "next_step":  # a step of each episode's end, then one that resets
        assert [s[0] for s in seen[: steps + 2]] == [1, 2, 3, 4, 0, 1]
        assert [s[2] for s in seen[:4]] == [1, 1, 0, 1]  # env 2 resets after its termination
        assert truncations.tolist() == [5, 5, 4]  # every 5 steps; env 2 from step 3 on
    else:  # reset within the step that ends it
        assert [s[0] for s in seen[: steps + 1]] == [1, 2, 3, 0, 1]
        assert [s[2] for s in seen[:3]] == [1, 0, 1]
        assert truncations.tolist() == [6, 6, 5]  # every 4 steps; env 2 from step 2 on
    envs.close()


def test_an_env_over_a_run_is_refused_and_the_run_kept(tmp_path):
    from ioc_mujoco.env import TrackingVectorEnv
    from ioc_mujoco.logs.outdir import OutputError

    api.simulate("default", duration=0.05, out=tmp_path / "run")
    before = _hashes(tmp_path)
    for make in (TrackingEnv, lambda **kw: TrackingVectorEnv(2, **kw)):
        with pytest.raises(OutputError, match="holds a run's results .* not an env's"):
            make(overrides=["duration=0.01"], out=tmp_path / "run")
    with pytest.raises(OutputError, match="would write over its own input"):
        TrackingEnv(str(tmp_path / "run" / "run.mcap"), out=tmp_path / "run", overwrite=True)
    assert _hashes(tmp_path) == before


def test_an_envs_folder_is_refused_unless_overwrite(tmp_path):
    from ioc_mujoco.logs.outdir import OutputError

    out = tmp_path / "env"
    env = TrackingEnv(overrides=["duration=0.003"], out=out)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(2))
    env.reset(seed=1)
    env.close()
    assert (out / ".owner").read_text() == "env\n"
    before = _hashes(tmp_path)
    assert {"env/run.mcap", "env/run.rrd", "env/episode-1/run.mcap"} <= set(before)
    with pytest.raises(OutputError, match=r"holds a run or an env's episodes already \(episode-1"):
        TrackingEnv(overrides=["duration=0.003"], out=out)
    assert _hashes(tmp_path) == before
    TrackingEnv(overrides=["duration=0.003"], out=out, overwrite=True).close()
    assert sorted(p.name for p in out.iterdir()) == [".lock", ".owner"]  # none of the old left


def test_disabled_autoreset_needs_the_ended_envs_reset():
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from ioc_mujoco.env import ResetNeeded, TrackingVectorEnv

    over = ["duration=0.003"]
    vec = TrackingVectorEnv(2, overrides=over, autoreset_mode="disabled")
    sync = SyncVectorEnv(
        [lambda: TrackingEnv(overrides=over)] * 2, autoreset_mode=AutoresetMode.DISABLED
    )
    # Gymnasium's reference over TrackingEnv refuses that step too (with an AssertionError)
    for envs, refusal in ((vec, ResetNeeded), (sync, AssertionError)):
        envs.reset(seed=0)
        for _ in range(3):
            truncated = envs.step(np.zeros((2, 2)))[3]
        assert truncated.all()
        with pytest.raises(refusal):
            envs.step(np.zeros((2, 2)))
        envs.reset(options={"reset_mask": np.array([True, False])})
        with pytest.raises(refusal):  # env 1 still ended
            envs.step(np.zeros((2, 2)))
        envs.reset(options={"reset_mask": np.array([False, True])})
        assert not envs.step(np.zeros((2, 2)))[3].any()
    vec.reset(seed=0)
    for _ in range(3):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ResetNeeded, match=r"^TrackingVectorEnv: env\(s\) 0, 1 have ended; "):
        vec.step(np.zeros((2, 2)))
