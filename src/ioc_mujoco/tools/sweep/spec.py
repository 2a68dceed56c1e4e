"""A sweep's spec: a base scenario, the controllers (each a scenario plus overrides), and a
design: a list of named ``[[case]]`` override sets, a ``[grid]`` (cartesian product of field
values), or a ``[random]`` design (``samples`` draws from uniform ranges, seeded). Every field
is checked before any run is made of it."""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import UserError


@dataclass(frozen=True)
class RunSpec:
    index: int
    run_id: str
    controller: str
    case: str
    seed: int
    scenario: str
    overrides: tuple[str, ...]
    duration: float | None
    model: str | None = None  # an MJCF arm: the scenario is derived for it (run --model)


def fail(path: Path, msg: str):
    raise UserError(f"sweep {path}: {msg}")


def load_spec(path: str | Path) -> tuple[dict, list[RunSpec]]:
    """The spec as data and the list of runs it asks for, in a fixed order."""
    path = Path(path)
    try:
        spec = tomllib.loads(path.read_text())
    except FileNotFoundError:
        fail(path, "no such file")
    except UnicodeDecodeError as exc:
        fail(path, f"not a text file in UTF-8 ({exc.reason} at byte {exc.start})")
    except OSError as exc:  # a folder, a file it may not read
        fail(path, f"cannot read it: {exc.strerror or exc}")
    except tomllib.TOMLDecodeError as exc:
        fail(path, f"not valid TOML: {exc}")
    allowed = {
        "name",
        "description",
        "scenario",
        "model",
        "duration",
        "seeds",
        "controllers",
        "case",
        "grid",
        "random",
    }
    unknown = sorted(set(spec) - allowed)
    if unknown:
        fail(path, f"{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")
    _check_fields(path, spec)
    base = spec.get("scenario", "default")
    seeds = spec.get("seeds", [0])
    controllers = spec.get("controllers", {"default": {}})
    designs = [k for k in ("case", "grid", "random") if k in spec]
    if len(designs) > 1:
        fail(path, f"use one design, not {' and '.join(designs)}")
    cases: list[tuple[str, list[str]]] = [("base", [])]
    if "case" in spec:
        cases = []
        for c in spec["case"]:
            cases.append((str(c["name"]), [str(v) for v in c.get("set", [])]))
    elif "grid" in spec:
        fields = list(spec["grid"])
        values = [spec["grid"][f] for f in fields]
        if not all(isinstance(v, list) and v for v in values):
            fail(path, "grid: every field needs a non-empty list of values")
        cases = [
            (
                ", ".join(f"{f}={_toml(v)}" for f, v in zip(fields, combo, strict=True)),
                [f"{f}={_toml(v)}" for f, v in zip(fields, combo, strict=True)],
            )
            for combo in itertools.product(*values)
        ]
    elif "random" in spec:
        rnd = dict(spec["random"])
        samples, seed = rnd.pop("samples", 10), rnd.pop("seed", 0)
        rng = np.random.default_rng(seed)
        cases = []
        for k in range(int(samples)):
            sets = [f"{f}={float(rng.uniform(r['low'], r['high'])):.6g}" for f, r in rnd.items()]
            cases.append((f"sample {k}", sets))
    runs = []
    for (cname, ctl), (case, sets), seed in itertools.product(controllers.items(), cases, seeds):
        overrides = tuple([str(v) for v in ctl.get("set", [])] + sets)
        scenario = str(ctl.get("scenario", base))
        model = ctl.get("model", spec.get("model"))
        model = _resolve_model(path, model) if model is not None else None
        key = [cname, case, seed, scenario, overrides, spec.get("duration")]
        key = json.dumps(key + ([model] if model else []))
        run_id = hashlib.sha1(key.encode()).hexdigest()[:12]
        runs.append(
            RunSpec(
                len(runs),
                run_id,
                cname,
                case,
                seed,
                scenario,
                overrides,
                spec.get("duration"),
                model,
            )
        )
    return spec, runs


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_strings(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def _check_fields(path: Path, spec: dict) -> None:
    """Each field of a spec has the type and range it needs (one line naming the first that
    does not), before any run is made of it."""
    for key in ("name", "description", "scenario", "model"):
        if key in spec and not isinstance(spec[key], str):
            fail(path, f"{key}: must be a string, not {spec[key]!r}")
    if "duration" in spec and not (_is_number(spec["duration"]) and spec["duration"] > 0):
        fail(path, f"duration: must be a number of seconds > 0, not {spec['duration']!r}")
    seeds = spec.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(_is_int(s) and s >= 0 for s in seeds):
        fail(path, f"seeds: must be a non-empty list of integers >= 0, not {seeds!r}")
    controllers = spec.get("controllers", {"default": {}})
    if not isinstance(controllers, dict) or not controllers:
        fail(path, "controllers: must be a table of name = {scenario = ..., set = [...]}")
    for name, ctl in controllers.items():
        where = f"controllers.{name}"
        if not isinstance(ctl, dict):
            fail(path, f"{where}: must be a table {{scenario = ..., set = [...], model = ...}}")
        extra = sorted(set(ctl) - {"scenario", "set", "model"})
        if extra:
            fail(path, f"{where}.{extra[0]}: unknown key (allowed: model, scenario, set)")
        for key in ("scenario", "model"):
            if key in ctl and not isinstance(ctl[key], str):
                fail(path, f"{where}.{key}: must be a string, not {ctl[key]!r}")
        if not _is_strings(ctl.get("set", [])):
            fail(path, f'{where}.set: must be a list of "PATH=VALUE" strings')
    if len(set(seeds)) != len(seeds):
        twice = next(s for s in seeds if seeds.count(s) > 1)
        fail(path, f"seeds: {twice} appears twice (each seed once: a run would be made twice)")
    if "case" in spec:
        if not isinstance(spec["case"], list) or not spec["case"]:
            fail(path, "case: must be one or more [[case]] tables")
        names = [c.get("name") for c in spec["case"] if isinstance(c, dict)]
        twice = next((n for n in names if isinstance(n, str) and names.count(n) > 1), None)
        if twice is not None:
            fail(path, f"case: the name {twice!r} is given to two cases (each needs its own)")
        for i, c in enumerate(spec["case"]):
            if not isinstance(c, dict) or not isinstance(c.get("name"), str):
                fail(path, f"case[{i}]: needs a name and a set = [...] list")
            extra = sorted(set(c) - {"name", "set"})
            if extra:
                fail(path, f"case[{i}].{extra[0]}: unknown key (allowed: name, set)")
            if not _is_strings(c.get("set", [])):
                fail(path, f'case[{i}].set: must be a list of "PATH=VALUE" strings')
    if "grid" in spec:
        grid = spec["grid"]
        if not isinstance(grid, dict) or not grid:
            fail(path, "grid: must be a table of field = [values]")
        for f, v in grid.items():
            if not isinstance(v, list) or not v:
                fail(path, f"grid.{f}: needs a non-empty list of values")
            seen = [json.dumps(x, sort_keys=True, default=str) for x in v]
            if len(set(seen)) != len(seen):
                twice = next(x for x, s in zip(v, seen, strict=True) if seen.count(s) > 1)
                fail(path, f"grid.{f}: the value {twice!r} appears twice (each value once)")
    if "random" in spec:
        rnd = spec["random"]
        if not isinstance(rnd, dict):
            fail(path, "random: must be a table (samples, seed, field = {low, high})")
        samples, seed = rnd.get("samples", 10), rnd.get("seed", 0)
        if not (_is_int(samples) and samples > 0):
            fail(path, f"random.samples: must be an integer > 0, not {samples!r}")
        if not (_is_int(seed) and seed >= 0):
            fail(path, f"random.seed: must be an integer >= 0, not {seed!r}")
        for f, r in rnd.items():
            if f in ("samples", "seed"):
                continue
            if not (
                isinstance(r, dict)
                and set(r) == {"low", "high"}
                and _is_number(r["low"])
                and _is_number(r["high"])
                and r["low"] <= r["high"]
            ):
                fail(path, f"random.{f}: must be {{low = ..., high = ...}}, numbers, low <= high")


def _resolve_model(spec_path: Path, model) -> str:
    """A shipped model name as it is; a path relative to the spec file."""
    from ...resources import shipped_models

    if not isinstance(model, str):
        fail(spec_path, "model: must be a shipped model name or an MJCF path")
    if model in shipped_models() or Path(model).is_absolute():
        return model
    return str((spec_path.parent / model).resolve())


def _toml(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and not np.isfinite(v):
        return "inf" if v > 0 else "-inf"
    return json.dumps(v)
