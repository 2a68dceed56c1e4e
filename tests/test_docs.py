"""Every code block of the README and of docs/ runs, so that the docs cannot drift from the code.

Blocks are read page by page and run in order in one scratch folder per page, which holds links to
the repository's examples, experiments, models, studies, scripts and test data (never to docs/,
so that a command writing a figure cannot overwrite the shipped one):
- ``python`` blocks are executed in one namespace per page;
- ``bash``, ``sh`` and ``console`` blocks are run command by command in bash; a trailing
  comment that says ``exit N`` gives the expected exit code (0 otherwise); in ``console``
  blocks only the lines that start with ``$ `` are commands, the others are the output shown;
- a block preceded by ``<!-- run by PATH -->`` takes minutes to hours: each of its commands must
  stand, verbatim, in that script, which is what runs it;
- ``text`` blocks (usage synopses, printed tables) and blocks without a language are not code.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINKED = ("examples", "experiments", "models", "studies", "scripts", "tests")
SHELLS = {"bash", "sh", "console", "shell"}
FENCE = re.compile(
    r"(?:<!--\s*run by (?P<by>\S+)\s*-->\s*\n)?^```(?P<lang>[\w-]*)\n(?P<body>.*?)^```", re.M | re.S
)
EXIT = re.compile(r"#[^\n]*?\bexit\s+(\d+)")
# pages whose code takes more than a few seconds (runs, a study, a tune): the slow tier runs
# them; test_every_documented_command_parses covers all pages in the fast one
SLOW_PAGES = {
    "README.md",
    "running.md",
    "study.md",
    "chain.md",
    "commands.md",
    "controllers.md",
    "viewers.md",
    "log_integrity.md",
    "logs.md",
    "real_robots.md",
    "stability.md",
    "study_arms.md",
}


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    lang: str
    body: str
    run_by: str | None


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    return [
        Block(page, text[: m.start("body")].count("\n") + 1, m["lang"], m["body"], m["by"])
        for m in FENCE.finditer(text)
    ]


def commands(block: Block) -> list[str]:
    """A block's shell commands: continuation lines joined, a console's output lines dropped."""
    lines, kept = block.body.splitlines(), []
    for ln in lines:
        if block.lang != "console":
            kept.append(ln)
        elif ln.startswith("$ "):
            kept.append(ln[2:])
        elif kept and kept[-1].rstrip().endswith("\\"):
            kept.append(ln)
    joined, out = "", []
    for ln in kept:
        joined += ln.rstrip()
        if joined.endswith("\\"):
            joined = joined[:-1] + " "
            continue
        if joined.strip() and not joined.lstrip().startswith("#"):
            out.append(joined.strip())
        joined = ""
    return out


def expected_exit(command: str) -> int:
    m = EXIT.search(command)
    return int(m[1]) if m else 0


def _scratch(tmp_path: Path) -> Path:
    for name in LINKED:
        (tmp_path / name).symlink_to(ROOT / name)
    for folder in sorted((ROOT / "docs").glob("**/")):  # docs/ and its folders, empty
        (tmp_path / folder.relative_to(ROOT)).mkdir(exist_ok=True)
    return tmp_path


def _env() -> dict[str, str]:
    env = dict(os.environ, RERUN_ANALYTICS="0", MPLBACKEND="Agg")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


INSTALL = re.compile(r"^(?:[^#]*?&&\s*)?pip install [^&#]*&&\s*")


def installed(command: str) -> str:
    """A command without the steps that make and fill its environment (venv, activate, pip
    install): the tests run in one already."""
    return INSTALL.sub("", command, count=1)


def _run_shell(command: str, cwd: Path, where: str) -> None:
    command = installed(command)
    want = expected_exit(command)
    p = subprocess.run(
        ["bash", "-c", command], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=600
    )
    assert p.returncode == want, (
        f"{where}: `{command}` exited {p.returncode}, the docs say {want}\n"
        f"stdout: {p.stdout[-2000:]}\nstderr: {p.stderr[-2000:]}"
    )


@pytest.mark.parametrize(
    "page",
    [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW_PAGES else p for p in PAGES],
    ids=lambda p: p.relative_to(ROOT).as_posix(),
)
def test_page_code_runs(page: Path, tmp_path: Path, monkeypatch) -> None:
    cwd = _scratch(tmp_path)
    monkeypatch.chdir(cwd)
    namespace: dict = {"__name__": f"docs_{page.stem}"}
    for block in blocks(page):
        where = f"{page.relative_to(ROOT)}:{block.line}"
        if block.run_by:
            script = (ROOT / block.run_by).read_text()
            for command in commands(block):
                bare = EXIT.sub("", command.split("  #")[0]).strip()
                assert bare in script, f"{where}: `{bare}` is not run by {block.run_by}"
        elif block.lang in SHELLS:
            for command in commands(block):
                _run_shell(command, cwd, where)
        elif block.lang == "python":
            exec(compile(block.body, where, "exec"), namespace)  # noqa: S102


def test_every_documented_command_parses() -> None:
    """The fast tier's share of test_page_code_runs: every ``ioc-mujoco`` command of every page
    (those run by a script too) is one the parser takes, and every python block compiles."""
    import shlex

    from ioc_mujoco import cli

    parser = cli.build_parser()
    seen = 0
    for page in PAGES:
        for block in blocks(page):
            where = f"{page.relative_to(ROOT)}:{block.line}"
            if block.lang == "python":
                compile(block.body, where, "exec")
            if block.lang not in SHELLS:
                continue
            for command in commands(block):
                if command.startswith("pip install") and "&&" in command:
                    command = command.split("&&", 1)[1].strip()
                argv = shlex.split(command, comments=True)
                if not argv or argv[0] != "ioc-mujoco":
                    continue
                assert not {"&&", "||", "|", ";", ">"} & set(argv), f"{where}: `{command}`"
                try:
                    parser.parse_args(argv[1:])
                except SystemExit as exc:  # --help and --version exit 0
                    assert exc.code in (0, None), f"{where}: `{command}` does not parse"
                seen += 1
    assert seen >= 40, seen


def test_every_page_is_linked_from_the_readme() -> None:
    readme = (ROOT / "README.md").read_text()
    for page in PAGES[1:]:
        name = page.relative_to(ROOT).as_posix()
        assert f"({name})" in readme, f"README does not link {name}"


LINK = re.compile(r"\]\((?!https?:)([^)#\s]*)(?:#([^)\s]+))?\)")
HEADING = re.compile(r"^#+ (.+)$", re.M)


def anchors(page: Path) -> set[str]:
    """The anchors GitHub gives a page's headings: lower case, punctuation dropped, spaces as
    hyphens."""
    return {
        re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
        for h in HEADING.findall(re.sub(r"^```.*?^```", "", page.read_text(), flags=re.M | re.S))
    }


def test_relative_links_resolve() -> None:
    for page in PAGES:
        where = page.relative_to(ROOT)
        for target, anchor in LINK.findall(page.read_text()):
            path = page.parent / target if target else page
            assert path.exists(), f"{where} links {target}, which is missing"
            if anchor and path.suffix == ".md":
                assert anchor in anchors(path), f"{where} links {target}#{anchor}: no such heading"


def test_the_readme_is_a_landing_page() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


def test_docs_speak_of_the_software() -> None:
    banned = re.compile(
        r"\b(this session|last session|previous session|today|used to say|until now|"
        r"last measured|we tried)\b",
        re.I,
    )
    for page in PAGES:
        for n, line in enumerate(page.read_text().splitlines(), 1):
            assert not banned.search(line), f"{page.name}:{n}: {line.strip()}"


def test_ci_runs_the_readme_quick_start() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    quick = next(b for b in blocks(ROOT / "README.md") if b.run_by == ".ci/run")
    for command in commands(quick):
        assert command.split("  #")[0].strip() in ci


def test_the_block_reader() -> None:
    page = ROOT / "README.md"
    demo = Block(page, 1, "console", "$ a \\\n  b   # exit 2\nout\n$ c\n", None)
    assert commands(demo) == ["a    b   # exit 2", "c"]
    assert [expected_exit(c) for c in commands(demo)] == [2, 0]
    assert commands(Block(page, 1, "bash", "# only a comment\nx  # note\n", None)) == ["x  # note"]
    venv = 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && pytest'
    assert installed(venv) == "pytest"
    assert installed('pip install -e ".[test]" && ioc-mujoco run  # 20 s') == (
        "ioc-mujoco run  # 20 s"
    )
    assert installed("ioc-mujoco run --duration 2") == "ioc-mujoco run --duration 2"
