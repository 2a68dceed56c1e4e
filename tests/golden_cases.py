"""The numbers a change of the stepping code must not move: digests of runs, env rollouts and a
study, computed by the public API only, so that the same file runs on an older tree.

    python tests/golden_cases.py write tests/data/golden.json [NAME ...]  # on the reference tree
    python tests/golden_cases.py check tests/data/golden.json   # on this tree

``tests/test_golden.py`` checks every case against ``tests/data/golden.json``, which was
written on the tree before the one stepping engine (commit 246c674) with the versions it
records; results are bit-exact only for one MuJoCo version on one architecture, so the test
skips elsewhere.

A case's digest is one SHA-256 per named array (its float64 bytes) or text: the Result's
arrays that are not all NaN (a baseline's empty neural columns are not numbers it made), the
summary's fields but the wall-clock ones, an env's observations, rewards and flags, a study's
results.csv and report.md. The summary's stability fields (``VERDICT_FIELDS``) are the
verdict's figures, not the stepping code's: ``differing`` leaves them out (the verdict's own
tests check them against independent computations and runs).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARMS = ROOT / "tests" / "data" / "arms"
EXAMPLES = ROOT / "examples"
WALL = ("wall_time_s", "real_time_factor")
VERDICT_FIELDS = (
    "stability_x",
    "stability_radius",
    "stability_condition_holds",
    "stability_peak_speed",
    "input_gain_ratio_min",
    "input_gain_ratio_max",
    "verdict",
)
# summary fields added after the reference tree: checked where the reference has them
ADDED_FIELDS = ("torque_at_limit_share",)


def differing(want: dict, got: dict) -> list[str]:
    """The digests that differ, the verdict's fields left out."""
    keys = set(want) | set(got)
    keys = {k for k in keys if not any(k.endswith("summary." + f) for f in VERDICT_FIELDS)}
    keys = {
        k for k in keys if k in want or not any(k.endswith("summary." + f) for f in ADDED_FIELDS)
    }
    return sorted(k for k in keys if want.get(k) != got.get(k))


ARRAYS = (
    "t",
    "q",
    "dq",
    "q_ref",
    "dq_ref",
    "u",
    "xhat",
    "ident_error",
    "weights",
    "ptrace",
    "V",
    "dV",
    "yu",
    "l",
    "signals",
)
SHIPPED = (
    "default",
    "paper",
    "tuned",
    "tuned_robust",
    "tuned_pd",
    "tuned_pd_robust",
    "tuned_pid",
    "tuned_pid_robust",
    "tuned_ct",
    "tuned_ct_robust",
    "tuned_sl",
    "tuned_sl_robust",
)
KINDS = ("inverse_optimal", "pd", "pid", "computed_torque")
# the plant and input features, each on the neural and the PD controller
FEATURES = {
    "noise": ["sensor.noise_std=[1e-4, 1e-3]"],
    "disturbance": [
        'disturbance.kind="step"',
        "disturbance.torque=[3.0, -1.0]",
        "disturbance.t0=0.5",
        "disturbance.duration=0.7",
    ],
    "event": ['event=[{kind="payload", t=0.8, mass=0.5}]'],
    "perturbed": [
        "plant.payload_mass=0.3",
        "plant.mass_scale=[1.2, 0.8]",
        "plant.damping_scale=0.5",
        "plant.coulomb_friction=[0.5, 0.1]",
    ],
    "euler": ['plant.kind="euler"'],
}
TEST_ARMS = ("vertical", "reacher_gear", "tendon_gripper", "servo", "finger_slide", "included")
MENAGERIE = ("panda", "xarm7", "wx250s", "ur5e", "iiwa14")
MENAGERIE_ENV = "IOC_GOLDEN_MENAGERIE"  # the Menagerie checkout, for a tree away from it


def _h(a) -> str:
    if isinstance(a, str):  # a path into the checkout (a model, a controller) names no checkout
        return hashlib.sha256(a.replace(str(ROOT), "<repo>").encode()).hexdigest()[:16]
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    return hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()[:16]


def result_digest(r) -> dict:
    out = {}
    for name in ARRAYS:
        a = getattr(r, name, None)
        if a is None:
            continue
        a = np.asarray(a, dtype=np.float64)
        if a.size and np.isnan(a).all():
            continue
        out[name] = _h(a)
    out.update({f"summary.{k}": _h(v) for k, v in summary_fields(r.summary).items()})
    out["steps"] = str(r.steps)
    out["diverged_at"] = str(r.diverged_at)
    return out


def summary_fields(summary: dict) -> dict:
    """The summary's fields as text, one digest each (a mismatch names its field)."""
    return {
        k: json.dumps(v, sort_keys=True, default=str) for k, v in summary.items() if k not in WALL
    }


# ---------------------------------------------------------------------------- the cases


def _sim(scenario="default", **kw):
    from ioc_mujoco import api

    return api.simulate(scenario, keep="all", **kw)


def _shipped(name, engine):
    def case():
        return result_digest(_sim(name, engine=engine, duration=None if engine == "c" else 3.0))

    return case


def _feature(feature, kind):
    def case():
        sets = [*FEATURES[feature], f'control.kind="{kind}"', "duration=2.0"]
        return result_digest(
            _sim("tuned" if kind == "inverse_optimal" else "tuned_pd", overrides=sets)
        )

    return case


def _arm(model, kind, duration=2.0):
    def case():
        return result_digest(
            _sim(
                "default", model=str(model), duration=duration, overrides=[f'control.kind="{kind}"']
            )
        )

    return case


def _user(path, cls, model=None):
    def case():
        return result_digest(
            _sim(
                "default",
                model=model,
                duration=2.0,
                overrides=[f'control.kind="{EXAMPLES / path}:{cls}"'],
            )
        )

    return case


def _batch_builtin():
    from ioc_mujoco import api
    from ioc_mujoco.batch import simulate_batch

    ss = [
        api.resolve("tuned", seed=i, duration=1.0, overrides=["sensor.noise_std=[1e-4, 1e-3]"])
        for i in range(3)
    ]
    ss += [api.resolve("tuned_pid", duration=1.0)]
    return {
        f"{i}.{k}": v
        for i, r in enumerate(simulate_batch(ss, threads=2))
        for k, v in result_digest(r).items()
    }


def _batch_user(model=None):
    def case():
        import importlib.util

        from ioc_mujoco import api
        from ioc_mujoco.batch import simulate_batch

        spec = importlib.util.spec_from_file_location(
            "batched_sliding_mode", EXAMPLES / "batched_sliding_mode.py"
        )
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        ss = [
            api.resolve(
                "default",
                model=model,
                seed=i,
                duration=1.5,
                overrides=["sensor.noise_std=[1e-4, 1e-3]"] if i else [],
            )
            for i in range(4)
        ]
        results = simulate_batch(ss, controller=mod.BatchedSlidingMode(), threads=2)
        return {f"{i}.{k}": v for i, r in enumerate(results) for k, v in result_digest(r).items()}

    return case


def _rollout(env, steps, seed, single=False):
    """Seeded random actions (a single env reset after each episode, a new seed each time);
    every observation, reward and flag, in one digest each."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows = {"obs": [obs], "reward": [], "terminated": [], "truncated": []}
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        rows["obs"].append(obs)
        rows["reward"].append(r)
        rows["terminated"].append(term)
        rows["truncated"].append(trunc)
        if single and (term or trunc):
            seed += 1
            obs, _ = env.reset(seed=seed)
            rows["obs"].append(obs)
    env.close()
    return {k: _h(np.asarray(v, dtype=np.float64)) for k, v in rows.items()}


ENV_SETS = ["duration=0.06", "sensor.noise_std=[1e-3, 1e-2]", "plant.max_speed=3.0"]


def _env(actions):
    def case():
        from ioc_mujoco.env import TrackingEnv

        return _rollout(TrackingEnv(overrides=ENV_SETS, actions=actions), 200, 5, single=True)

    return case


def _vector(mode, actions, model=None, sets=ENV_SETS):
    def case():
        from ioc_mujoco.env import TrackingVectorEnv

        env = TrackingVectorEnv(
            num_envs=5, overrides=sets, model=model, autoreset_mode=mode, actions=actions
        )
        return _rollout(env, 200, 9)

    return case


def _window(text: str) -> str:
    """A study's text with the window its runs were scored on: trees up to 246c674 wrote
    "[5, 20] s" whatever the window was (here [5, 6] s, duration 6 s); the numbers are kept."""
    return text.replace("[5, 20] s", "[5, 6] s")


def _study():
    from ioc_mujoco.tools import plant_sets, study, tuning

    # the study as 246c674 made it: without the signal-chain cases, the margins, the
    # convergence tables and the paired tests it gained later
    protocol = getattr(study, "protocol", None)
    chain_cases = getattr(plant_sets, "CHAIN_CASES", None)
    margins = getattr(protocol, "MARGINS", None)
    convergence = getattr(protocol, "CONVERGENCE", None)
    spread = getattr(protocol, "SPREAD", None)
    if spread is not None:
        protocol.SPREAD = False
    if chain_cases is not None:
        plant_sets.CHAIN_CASES = ()
    if margins is not None:
        protocol.MARGINS = protocol.CONVERGENCE = False
    try:
        return _tiny_study(study, tuning)
    finally:
        if chain_cases is not None:
            plant_sets.CHAIN_CASES = chain_cases
        if margins is not None:
            protocol.MARGINS, protocol.CONVERGENCE = margins, convergence
        if spread is not None:
            protocol.SPREAD = spread


def _tiny_study(study, tuning):

    proto = tuning.protocol(model=str(ARMS / "vertical.xml"), sets=("duration=6.0",))
    with tempfile.TemporaryDirectory() as tmp:
        report = study.run_study(
            proto,
            Path(tmp) / "a",
            "tiny",
            kinds=["inverse_optimal", "pd", "slotine_li"],
            progress=False,
        )
        folder = report.parent
        return {
            "results.csv": _h((folder / "results.csv").read_text()),
            "report.md": _h(_window(report.read_text())),
            **{
                f"scenarios/{p.name}": _h(_window(p.read_text()))
                for p in sorted((folder / "scenarios").glob("*.toml"))
            },
        }


def _mcap_log(scenario, sets=()):
    """A logged run's MCAP read back as arrays (the logs carry the same numbers)."""

    def case():
        from ioc_mujoco.logs.mcap_read import read_log

        with tempfile.TemporaryDirectory() as tmp:
            _sim(scenario, duration=2.0, overrides=list(sets), out=Path(tmp) / "r", rrd=False)
            log = read_log(Path(tmp) / "r" / "run.mcap")
            arrays = log.arrays if hasattr(log, "arrays") else log
            return {
                k: _h(v)
                for k, v in sorted(arrays.items())
                if isinstance(v, np.ndarray)
                and v.dtype.kind == "f"
                and not (v.size and np.isnan(v).all())
            }

    return case


def _menagerie_table():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "menagerie_table", ROOT / "scripts" / "menagerie_table.py"
    )
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    return table


def menagerie_source(table=None) -> Path | None:
    """The Menagerie checkout: ``$IOC_GOLDEN_MENAGERIE`` (how test_golden tells a tree it
    extracted elsewhere), or ``../shared/menagerie`` beside this tree (``table``: the loaded
    scripts/menagerie_table.py), or None."""
    given = os.environ.get(MENAGERIE_ENV)
    return Path(given) if given else (table or _menagerie_table()).menagerie_dir()


def menagerie_arms() -> dict[str, Path]:
    """The prepared Menagerie copies (``scripts/menagerie_table.py``), or {} without them."""
    table = _menagerie_table()
    source = menagerie_source(table)
    if source is None:
        return {}
    out = Path(tempfile.mkdtemp(prefix="golden-menagerie-"))
    return table.prepare(out, source)


def pusher() -> Path | None:
    """Gymnasium's pusher arm (v5 MJCF, shipped in its wheel), if Gymnasium is installed."""
    try:
        import gymnasium
    except ImportError:
        return None
    path = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "pusher_v5.xml"
    return path if path.is_file() else None


def cases(menagerie: dict[str, Path] | None = None) -> dict:
    """name -> a function giving the case's digests."""
    out = {}
    for name in SHIPPED:
        out[f"shipped/{name}/c"] = _shipped(name, "c")
        out[f"shipped/{name}/python"] = _shipped(name, "python")
    for feature in FEATURES:
        for kind in ("inverse_optimal", "pd"):
            out[f"feature/{feature}/{kind}"] = _feature(feature, kind)
    for arm in ("seven_joint_arm", *TEST_ARMS):
        model = arm if arm == "seven_joint_arm" else ARMS / f"{arm}.xml"
        for kind in KINDS:
            out[f"arm/{arm}/{kind}"] = _arm(model, kind)
    out["arm/three_link/inverse_optimal"] = _arm(
        ROOT / "tests" / "data" / "three_link.xml", "inverse_optimal"
    )
    p = pusher()
    if p is not None:
        for kind in KINDS:
            out[f"arm/pusher/{kind}"] = _arm(p, kind)
    for label in MENAGERIE:
        if menagerie and label in menagerie:
            for kind in KINDS:
                out[f"menagerie/{label}/{kind}"] = _arm(menagerie[label], kind, 1.0)
    out["user/sliding_mode"] = _user("sliding_mode.py", "SlidingMode")
    out["user/sliding_mode/vertical"] = _user(
        "sliding_mode.py", "SlidingMode", str(ARMS / "vertical.xml")
    )
    out["user/my_controller"] = _user("my_controller.py", "MyController")
    out["user/batched_one_arm"] = _user("batched_sliding_mode.py", "BatchedSlidingMode")
    out["batch/builtin"] = _batch_builtin
    out["batch/user"] = _batch_user()
    out["batch/user/tendon_gripper"] = _batch_user(str(ARMS / "tendon_gripper.xml"))
    for actions in ("normalized", "torque"):
        out[f"env/single/{actions}"] = _env(actions)
        for mode in ("NextStep", "SameStep"):
            out[f"env/vector/{mode}/{actions}"] = _vector(mode, actions)
    out["env/vector/tendon_gripper"] = _vector(
        "NextStep", "torque", str(ARMS / "tendon_gripper.xml"), ["duration=0.05"]
    )
    out["mcap/default"] = _mcap_log("default")
    out["mcap/tuned_pd_noise"] = _mcap_log("tuned_pd", ["sensor.noise_std=[1e-4, 1e-3]"])
    out["study/vertical_tiny"] = _study
    return out


def compute(names=None, menagerie=None) -> dict[str, dict]:
    all_cases = cases(menagerie)
    out = {}
    for name in names or all_cases:
        out[name] = all_cases[name]()
    return out


def versions() -> dict:
    import platform

    import mujoco

    return {
        "mujoco": mujoco.__version__,
        "machine": platform.machine(),
        "numpy": np.__version__,
        "cpu": cpu_features(),
    }


def cpu_features() -> list[str]:
    """The instruction sets numpy dispatches to on this CPU: its sin, exp and sums (the
    references, the logs' arrays) and glibc's libm round differently on AVX-512 than on AVX2,
    so digests are bit-exact only between machines that share them."""
    from numpy._core._multiarray_umath import __cpu_features__

    return sorted(k for k, on in __cpu_features__.items() if on)


def main(argv: list[str]) -> int:
    verb, path = argv[0], Path(argv[1])
    menagerie = menagerie_arms()
    all_cases = cases(menagerie)
    if verb == "write":  # every case, or those named after the path
        digests = {}
        for name, fn in all_cases.items():
            if argv[2:] and name not in argv[2:]:
                continue
            print(name, flush=True)
            try:
                digests[name] = fn()
            except Exception as exc:  # recorded: a case that fails must keep failing the same
                digests[name] = {"error": f"{type(exc).__name__}: {exc}"[:300]}
                print("  error:", digests[name]["error"], flush=True)
        path.write_text(
            json.dumps({"versions": versions(), "cases": digests}, indent=1, sort_keys=True) + "\n"
        )
        return 0
    golden = json.loads(path.read_text())["cases"]
    bad = 0
    for name, fn in all_cases.items():
        if name not in golden:
            print("new (not in the file):", name)
            continue
        try:
            got = fn()
        except Exception as exc:
            got = {"error": f"{type(exc).__name__}: {exc}"[:300]}
        want = golden[name]
        diff = differing(want, got)
        if diff:
            bad += 1
            why = f" ({got['error']})" if "error" in got else ""
            print(f"DIFFERS {name}{why}: {', '.join(diff)[:300]}", flush=True)
        else:
            print(f"ok {name}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
