"""The reference page of the public Python API (``docs/reference/api.md``), read from the code:
every name ``ioc_mujoco`` exports and those of ``ioc_mujoco.env``, each with its signature and
the first paragraph of its docstring.

    python -m ioc_mujoco.tools.api_reference > docs/reference/api.md
"""

from __future__ import annotations

import dataclasses
import enum
import inspect
from typing import Any

import ioc_mujoco

from .. import env

# Parameters on one line up to this width, one per line beyond it (as ruff formats a call)
WIDTH = 88


def summary(obj: Any) -> str:
    """The first paragraph of an object's own docstring, on one line ("" without one)."""
    doc = obj.__doc__
    if not doc or (dataclasses.is_dataclass(obj) and doc.startswith(obj.__name__ + "(")):
        return ""  # none, or the signature that dataclasses write for a class without one
    first = inspect.cleandoc(doc).split("\n\n", 1)[0]
    return " ".join(first.split()).replace("``", "`")


def _default(value: Any) -> str:
    if isinstance(value, enum.Enum):
        return f"{type(value).__name__}.{value.name}"
    return repr(value)


def _parameter(p: inspect.Parameter) -> str:
    text = p.name
    if p.kind is p.VAR_POSITIONAL:
        text = "*" + text
    elif p.kind is p.VAR_KEYWORD:
        text = "**" + text
    if p.annotation is not p.empty:
        text += f": {p.annotation}"
    if p.default is not p.empty:
        text += (
            f" = {_default(p.default)}"
            if p.annotation is not p.empty
            else f"={_default(p.default)}"
        )
    return text


def signature(name: str, obj: Any) -> str:
    """``name(parameters) -> returns``, one parameter a line where one line is too long."""
    sig = inspect.signature(obj)
    params, previous = [], None
    for p in sig.parameters.values():
        if p.kind is p.KEYWORD_ONLY and previous not in (p.KEYWORD_ONLY, p.VAR_POSITIONAL):
            params.append("*")
        params.append(_parameter(p))
        previous = p.kind
    if params[:1] == ["self"]:
        params = params[1:]
    shown = sig.return_annotation is not sig.empty and not inspect.isclass(obj)
    returns = f" -> {sig.return_annotation}" if shown else ""
    flat = f"{name}({', '.join(params)}){returns}"
    if len(flat) <= WIDTH:
        return flat
    return f"{name}(\n" + "".join(f"    {p},\n" for p in params) + f"){returns}"


def _members(cls: type) -> list[tuple[str, Any]]:
    """The public methods and properties a class defines itself (not its bases')."""
    out = []
    for key, value in vars(cls).items():
        if key.startswith("_"):
            continue
        if isinstance(value, property) or inspect.isfunction(value):
            out.append((key, value))
    return out


def _entry(qualname: str, obj: Any) -> list[str]:
    lines = [f"### `{qualname}`", ""]
    if inspect.isclass(obj) and issubclass(obj, BaseException):  # no signature of its own
        bases = ", ".join(
            f"`{b.__qualname__}`"
            if b.__module__ == "builtins"
            else f"`{b.__module__}.{b.__name__}`"
            for b in obj.__bases__
        )
        lines += [f"An exception, a subclass of {bases}.", ""]
        return lines + ([summary(obj), ""] if summary(obj) else [])
    if inspect.isclass(obj) or callable(obj):
        name = qualname.rsplit(".", 1)[1]
        if dataclasses.is_dataclass(obj):
            kind = "frozen dataclass" if obj.__dataclass_params__.frozen else "dataclass"
            lines += [f"A {kind}.", ""]
        lines += ["```text", signature(name, obj), "```", ""]
        if summary(obj):
            lines += [summary(obj), ""]
        if inspect.isclass(obj):
            for key, member in _members(obj):
                if isinstance(member, property):
                    head = f"- `{key}` (property)"
                    text = summary(member.fget)
                else:
                    head = f"- `{signature(key, member).replace(chr(10), ' ')}`"
                    text = summary(member)
                lines.append(f"{head}: {text}" if text else head)
            if _members(obj):
                lines.append("")
    else:
        lines += [f"A `{type(obj).__name__}`: `{obj!r}`.", ""]
    return lines


def markdown() -> str:
    """The whole page, as committed in docs/reference/api.md."""
    lines = [
        "# Python API",
        "",
        "<!-- Generated from the code by `python -m ioc_mujoco.tools.api_reference`; edit the "
        "docstrings, not this page. -->",
        "",
        "The names `ioc_mujoco` exports, and those of `ioc_mujoco.env` (the `gym` extra), each "
        "with its signature and the first paragraph of its docstring; `help(name)` gives the "
        "rest. The fields of a `Scenario`, with their units: [scenario.md](scenario.md). How to "
        "use them: [running.md](../guide/running.md), [controllers.md](../guide/controllers.md), "
        "[batched.md](../guide/batched.md), [gymnasium.md](../guide/gymnasium.md).",
        "",
        "The page is generated from the code, and a test checks that it is current. After a "
        "change to a public name:",
        "",
        "```bash",
        "python -m ioc_mujoco.tools.api_reference > docs/reference/api.md",
        "```",
        "",
        "## `ioc_mujoco`",
        "",
    ]
    for name in ioc_mujoco.__all__:
        if name == "__version__":
            lines += ["### `ioc_mujoco.__version__`", "", "The installed version, a string.", ""]
            continue
        lines += _entry(f"ioc_mujoco.{name}", getattr(ioc_mujoco, name))
    lines += ["## `ioc_mujoco.env`", "", summary(env), ""]
    for name in env.__all__:
        lines += _entry(f"ioc_mujoco.env.{name}", getattr(env, name))
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
