"""The vector env against Gymnasium's own SyncVectorEnv over TrackingEnv (its reference
implementation of the vector API and of autoreset), and the id's registration."""

import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env, data_equivalence  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

from ioc_mujoco import ENV_ID  # noqa: E402
from ioc_mujoco.env import TrackingEnv, TrackingVectorEnv  # noqa: E402
from ioc_mujoco.logs.mcap_read import read_log  # noqa: E402
from ioc_mujoco.run import kernel  # noqa: E402

pytestmark = pytest.mark.skipif(kernel.load() is None, reason=f"no kernel: {kernel.why_not()}")

NOISY = ["duration=0.06", "sensor.noise_std=[1e-3, 1e-2]", "plant.max_speed=3.0"]


def _pair(mode, overrides, n=3, **kw):
    vec = TrackingVectorEnv(num_envs=n, overrides=overrides, autoreset_mode=mode, **kw)
    sync = SyncVectorEnv(
        [lambda: TrackingEnv(overrides=overrides, **kw) for _ in range(n)], autoreset_mode=mode
    )
    return vec, sync


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("actions", ["normalized", "torque"])
def test_equals_sync_vector_env_over_tracking_env(mode, actions):
    """Bit for bit, through episodes that end by truncation and by divergence (a tight speed
    bound under random torques), autoresets and per-env seeds."""
    vec, sync = _pair(mode, NOISY, actions=actions)
    assert vec.observation_space == sync.observation_space
    assert vec.action_space == sync.action_space
    assert vec.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    steps = _lockstep(vec, sync, 200, action_seed=7, reset_seed=11)
    assert all(vec.observation_space.contains(a[0]) for a in steps)
    ended = {
        "terminated": sum(int(a[2].sum()) for a in steps),
        "truncated": sum(int(a[3].sum()) for a in steps),
    }
    assert ended["terminated"] > 0 and ended["truncated"] > 0, ended


def _lockstep(vec, sync, steps: int, action_seed: int, reset_seed: int) -> list:
    """Both envs reset and stepped with the same random actions, compared bit for bit at every
    step; the vector env's step results, and both envs closed."""
    vec.action_space.seed(action_seed)
    a, b = vec.reset(seed=reset_seed), sync.reset(seed=reset_seed)
    assert data_equivalence(a, b, exact=True)
    results = []
    for _ in range(steps):
        action = vec.action_space.sample()
        a, b = vec.step(action), sync.step(action)
        assert data_equivalence(a, b, exact=True), (a, b)
        results.append(a)
    vec.close()
    sync.close()
    return results


@pytest.mark.parametrize("actions", ["normalized", "torque"])
def test_actions_that_are_not_finite_end_the_episode_alike(actions):
    """A NaN action diverges its env in both (not stepped, reward -1e12, as simulate calls
    it), infinite ones are clipped; bit for bit through the autoresets that follow."""
    vec, sync = _pair(AutoresetMode.NEXT_STEP, ["duration=0.05"], n=4, actions=actions)
    a, b = vec.reset(seed=1), sync.reset(seed=1)
    rng = np.random.default_rng(2)
    terminated = 0
    for k in range(80):
        action = rng.uniform(-1, 1, (4, 2)) * (1.0 if actions == "normalized" else 20.0)
        if k % 7 == 3:
            action[k % 4, k % 2] = [np.nan, np.inf, -np.inf][k % 3]
        a, b = vec.step(action), sync.step(action)
        assert data_equivalence(a, b, exact=True), (k, a, b)
        terminated += int(a[2].sum())
        if a[2].any():
            assert (a[1][a[2]] == -1e12).all()
    assert terminated > 0
    vec.close()
    sync.close()


def test_block_boundaries_change_nothing(monkeypatch):
    """Blocks of 5 steps (each env is observed after its next block is given): still equal to
    SyncVectorEnv, through episodes that end at a block's first step and elsewhere."""
    from ioc_mujoco import env
    from ioc_mujoco.run.engine import make_engine
    from ioc_mujoco.run.rows import RowLayout

    def engine(s, plants, threads=None):  # the vector env's (three arms) only
        block = 5 if len(plants) > 1 else 1000
        return make_engine(
            plants, [s] * len(plants), None, RowLayout.of(s.n_joints), threads=threads, block=block
        )

    monkeypatch.setattr(env, "_engine", engine)
    vec, sync = _pair(AutoresetMode.NEXT_STEP, NOISY, actions="torque")
    steps = _lockstep(vec, sync, 150, action_seed=3, reset_seed=2)
    assert sum(int(a[2].sum() + a[3].sum()) for a in steps) > 0  # episodes ended on the way


@pytest.mark.parametrize("model", [None, "seven_joint_arm"])
def test_rewards_observations_and_flags_in_c_equal_numpy(model):
    """The C outputs of a period (ioc_env_outputs) bit for bit against env.reward and
    env.clip_observation, on states and observations with NaN, infinities and values beyond
    the bounds, for 2 and 7 joints (numpy sums fewer than 8 terms in index order); the flags
    and the rewards of resetting envs and of torques that are not finite."""
    from ioc_mujoco.env import FAILED_REWARD, clip_observation, reward
    from ioc_mujoco.run.engine import DIVERGED, ENDED, RUNNING
    from ioc_mujoco.run.kernel.engine import address

    vec = TrackingVectorEnv(num_envs=9, model=model, overrides=["duration=0.01"])
    vec.reset(seed=0)
    arms, n, rng = vec.arms, vec.n, np.random.default_rng(4)
    arms.state[:] = rng.normal(size=arms.state.shape) * 10.0 ** rng.integers(
        -9, 9, arms.state.shape
    )
    arms.obs[:] = rng.normal(size=arms.obs.shape) * 10.0 ** rng.integers(-9, 9, arms.obs.shape)
    arms.state[1, 0], arms.state[2, n] = np.nan, np.inf
    arms.obs[3, 2 * n], arms.obs[4, 0], arms.obs[5, 1], arms.obs[6, 3 * n] = (
        np.nan,
        np.inf,
        -np.inf,
        1e300,
    )
    arms.status[:] = [RUNNING, DIVERGED, DIVERGED, ENDED, DIVERGED, ENDED, RUNNING, DIVERGED, 0]
    arms.u[:] = 1.0
    arms.u[4, 0], arms.u[7, n - 1] = np.nan, -np.inf  # 4: resetting; 7: failed torques
    resetting = np.zeros(9, bool)
    resetting[[4, 5]] = True
    with np.errstate(over="ignore", invalid="ignore"):  # 1e300 squared, on purpose
        numpy_rewards = reward(arms.state, arms.obs[:, 2 * n :], 0.01)
    expected = numpy_rewards.copy()
    expected[[4, 5]], expected[7] = 0.0, FAILED_REWARD
    for given in (None, numpy_rewards):  # given: numpy's sums (n >= 8)
        rewards, obs, terminated, truncated, done, n_done = arms.outputs(
            address(vec._period.high), 0.01, FAILED_REWARD, address(resetting), given
        )
        np.testing.assert_array_equal(rewards, expected)
        np.testing.assert_array_equal(obs, clip_observation(arms.obs, vec._period.high))
        assert np.flatnonzero(terminated).tolist() == [1, 2, 7]
        assert np.flatnonzero(truncated).tolist() == [3]
        assert (done == terminated | truncated).all() and n_done == 4
    assert rewards[1] == rewards[2] == FAILED_REWARD and np.isfinite(obs).all()
    vec.close()


@pytest.mark.parametrize("actions", ["normalized", "torque"])
def test_torques_in_c_equal_numpy(actions):
    """The C torques of the vector env's actions (ioc_env_act) bit for bit against
    env.torques, on NaN, infinities, signed zeros and values beyond the bounds, with finite,
    zero and infinite limits."""
    from ioc_mujoco.env import torques

    vec = TrackingVectorEnv(num_envs=64, overrides=["duration=0.01"], actions=actions)
    vec.reset(seed=0)
    arms, rng = vec.arms, np.random.default_rng(5)
    limit = rng.choice([0.0, 0.5, 15.0, 150.0, np.inf], size=(64, 2))
    for b in range(64):  # each arm's own array, which its ioc_arm points into
        arms._keep[b]["limit"][:] = limit[b]
    a = rng.normal(size=(64, 2)) * 10.0 ** rng.integers(-3, 4, (64, 2))
    a.flat[rng.choice(a.size, 40, replace=False)] = rng.choice(
        [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 150.0, -150.0], 40
    )
    with np.errstate(invalid="ignore"):  # 0 x inf, on purpose
        expected = torques(a, actions, limit)
    arms.act(a, actions == "normalized")
    np.testing.assert_array_equal(arms.u, expected)
    assert (np.signbit(arms.u) == np.signbit(expected)).all()  # zeros of the same sign
    vec.close()


def test_info_masks_belong_to_the_caller():
    """Each step's info masks are its own arrays: a wrapper may write them."""
    env = TrackingVectorEnv(num_envs=3, overrides=["duration=0.01"])
    env.reset(seed=0)
    info = env.step(np.zeros((3, 2)))[4]
    info["_t"][0] = info["_step"][1] = False
    nxt = env.step(np.zeros((3, 2)))[4]
    assert nxt["_t"].all() and nxt["_step"].all()
    assert info["_t"].tolist() == [False, True, True]
    assert info["_step"].tolist() == [True, False, True]
    env.close()


def test_per_env_seeds_and_determinism():
    env = TrackingVectorEnv(num_envs=4, overrides=NOISY)
    first, _ = env.reset(seed=[5, 6, 5, 6])
    np.testing.assert_array_equal(first[0], first[2])
    assert not np.array_equal(first[0], first[1])
    traces = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for _ in range(30):
            trace.append(env.step(np.zeros((4, 2)))[0])
        traces.append(np.array(trace))
    np.testing.assert_array_equal(traces[0], traces[1])
    env.close()


def test_disabled_autoreset_resets_by_mask():
    vec, sync = _pair(AutoresetMode.DISABLED, ["duration=0.01"], n=2)
    a, b = vec.reset(seed=1), sync.reset(seed=1)
    for _ in range(10):
        a, b = vec.step(np.zeros((2, 2))), sync.step(np.zeros((2, 2)))
    assert a[3].all() and data_equivalence(a, b, exact=True)
    mask = np.array([True, False])
    a, b = vec.reset(options={"reset_mask": mask}), sync.reset(options={"reset_mask": mask})
    assert data_equivalence(a[0], b[0], exact=True) and list(a[1]["step"]) == [0, 10]


def test_make_vec_on_any_arm_with_logs(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        envs = gym.make_vec(
            ENV_ID,
            num_envs=2,
            vectorization_mode="vector_entry_point",
            model="seven_joint_arm",
            overrides=["duration=0.02"],
            out=tmp_path,
        )
    assert isinstance(envs, TrackingVectorEnv) and envs.single_action_space.shape == (7,)
    envs.reset(seed=0)
    for _ in range(25):  # 20 steps, an autoreset, 4 steps of a second episode
        envs.step(envs.action_space.sample())
    envs.close()
    first, second = (
        read_log(tmp_path / "env-1" / "run.mcap"),
        read_log(tmp_path / "env-1" / "episode-1" / "run.mcap"),
    )
    assert list(first.steps) == list(range(21)) and list(second.steps) == list(range(4))


def test_check_env_prints_no_warning():
    env = gym.make(ENV_ID, overrides=["duration=0.5"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    env.close()


@pytest.mark.parametrize("order", ["ioc_mujoco, gymnasium", "gymnasium, ioc_mujoco"])
def test_import_registers_the_id_in_either_order(order):
    code = (
        f"import sys, {order}\n"
        f"env = gymnasium.make({ENV_ID!r}, overrides=['duration=0.01'])\n"
        "env.reset(seed=0)\n"
        f"vec = gymnasium.make_vec({ENV_ID!r}, num_envs=2, overrides=['duration=0.01'])\n"
        "print(type(env.unwrapped).__name__, type(vec).__name__)\n"
    )
    done = subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["TrackingEnv", "TrackingVectorEnv"]


def test_import_alone_loads_no_gymnasium():
    code = "import sys, ioc_mujoco; print('gymnasium' in sys.modules, 'mujoco' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.split() == ["False", "False"], done.stderr


def test_bench_vector_runs_and_refuses_bad_input():
    import json

    cli = [sys.executable, "-m", "ioc_mujoco", "bench", "--vector"]
    done = subprocess.run(
        [*cli, "--arms", "4", "--duration", "0.05", "--repeats", "1", "--json"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["arms"] == 4 and report["steps_per_arm"] == 50
    rates = report["env_steps_per_s"]
    assert set(rates) == {"batched_numpy_pd", "builtin_pd", "vector_env", "sync_vector_env"}
    assert all(v > 0 for v in rates.values())
    bad = subprocess.run([*cli, "--arms", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0, bad.stderr
    assert "--arms must be >= 1" in bad.stderr
