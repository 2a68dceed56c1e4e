"""What a tune writes: each search's winner as a scenario file."""

from __future__ import annotations

import json
import math
from pathlib import Path

from ... import api
from ...resources import scenarios_dir
from .protocol import BASE, SHORT, TRAINING, Protocol, window


def scenario_name(kind: str, robust: bool) -> str:
    if ":" in kind:
        return f"tuned_{kind.rpartition(':')[2].lower()}" + ("_robust" if robust else "")
    name = "tuned" if kind == "inverse_optimal" else f"tuned_{SHORT[kind]}"
    return name + ("_robust" if robust else "")


def _how(proto: Protocol, robust: bool) -> str:
    return (
        f"robustly, on the {len(proto.training())} training plants of plant_sets.training"
        if robust
        else "on the nominal plant"
    )


def write_scenario(kind: str, robust: bool, study, trials: int, seed: int, sampler: str) -> Path:
    """The Pelican's winner as ``scenarios/<name>.toml`` (``--write``): base default plus its
    control/identifier tables (a user's class: into the working directory)."""
    name = scenario_name(kind, robust)
    overrides = study.best_trial.user_attrs["overrides"]
    s = api.resolve(BASE, overrides=overrides)
    data = s.to_dict()
    how = (
        f"robustly, on the {len(TRAINING)} training plants of tuning.TRAINING"
        if robust
        else "on the nominal plant"
    )
    description = f"{kind} tuned {how} ({trials} {sampler} trials, seed {seed})."
    lines = [f'base = "{BASE}"', f'name = "{name}"', f"description = {json.dumps(description)}"]
    for table in ("identifier", "control"):
        lines += ["", f"[{table}]"] + [f"{k} = {_toml(v)}" for k, v in data[table].items()]
    head = (
        f"# Written by `ioc-mujoco tune --write` (tuning.py; {trials} {sampler} trials, "
        f"seed {seed}): {kind}, tuned {how}.\n"
        f"# Objective: mean log10 of the larger joint's RMS error over {window(s)} = "
        f"{study.best_value:.4f} ({10**study.best_value * 1e3:.4g} mrad).\n"
    )
    path = (Path.cwd() if ":" in kind else scenarios_dir()) / f"{name}.toml"
    path.write_text(head + "\n".join(lines) + "\n")
    return path


def write_winner(
    proto: Protocol,
    kind: str,
    robust: bool,
    study,
    folder: Path,
    trials: int,
    seed: int,
    sampler: str,
) -> Path:
    """The winner as a complete scenario file ``folder/<name>.toml`` (no base: it runs
    anywhere the arm's MJCF is), written to a temporary name and renamed."""
    import tomli_w

    from ...resources import models_dir

    name = scenario_name(kind, robust)
    s = api.resolve(proto.base, overrides=study.best_trial.user_attrs["overrides"])
    data = s.to_dict()
    model = Path(data["plant"]["model"])
    if model.parent.resolve() == models_dir().resolve():
        data["plant"]["model"] = model.stem  # a shipped model by its name
    data["name"] = f"{name}-{proto.label}"
    data["description"] = (
        f"{kind} tuned {_how(proto, robust)} of {proto.label} "
        f"({trials} {sampler} trials, seed {seed}) by ioc-mujoco tune"
    )
    head = (
        f"# Written by ioc-mujoco tune ({trials} {sampler} trials, seed {seed}): {kind} on "
        f"{proto.label}, tuned {_how(proto, robust)}.\n"
        f"# Objective: mean log10 of the worst joint's RMS error over {window(s)} = "
        f"{study.best_value:.4f} ({10**study.best_value * 1e3:.4g} mrad).\n"
    )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(head + tomli_w.dumps(data))
    tmp.replace(path)
    return path


def _toml(v) -> str:
    """A TOML literal on one line (numbers, strings, nested arrays)."""
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)
