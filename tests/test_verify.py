"""Digests and ``ioc-mujoco verify``: a flipped bit in any file a run writes is found and named,
an untouched run, sweep or study folder verifies, and replay and plot warn of a log that is not
the one its run wrote."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ioc_mujoco
from ioc_mujoco import cli
from ioc_mujoco.logs import digests

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "ioc_mujoco"]
RUN_FILES = ("run.mcap", "run.rrd", "summary.json")  # what `run` writes


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A 0.2 s run with both logs."""
    out = tmp_path_factory.mktemp("verify") / "run"
    ioc_mujoco.simulate("default", duration=0.2, out=out, keep="none")
    return out


def _copy(src: Path, dst: Path) -> Path:
    return Path(shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock")))


def _flip(path: Path, where: str, bit: int = 2) -> int:
    data = bytearray(path.read_bytes())
    at = len(data) // 2 if where == "middle" else 50
    data[at] ^= 1 << bit
    path.write_bytes(bytes(data))
    return at


def _verify(folder: Path, capsys) -> tuple[int, list[str]]:
    code = cli.main(["verify", str(folder)])
    return code, capsys.readouterr().out.splitlines()


def test_a_run_records_its_logs_digests_and_seals_its_summary(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["files"]) == {"run.mcap", "run.rrd"}
    for name, entry in summary["files"].items():
        assert (entry["sha256"], entry["bytes"]) == digests.sha256(run_dir / name)
    assert list(summary)[-1] == "sha256" and digests.seal_holds(summary) is True
    assert digests.seal_holds({**summary, "steps": summary["steps"] + 1}) is False


def test_a_run_digests_the_files_it_wrote_and_no_other(tmp_path):
    (tmp_path / "notes.txt").write_text("the user's, there before the run\n")
    before = {p.name for p in tmp_path.iterdir()}
    for name in (
        "run.mcap",
        "run.rrd",
        "view.rbl",
        "extra.bin",
        "summary.json",
        "run.mcap.partial",
    ):
        (tmp_path / name).write_bytes(name.encode())
    (tmp_path / ".lock").write_text("1\n")
    assert digests.run_files(tmp_path, before) == ["extra.bin", "run.mcap", "run.rrd", "view.rbl"]
    assert digests.run_files(tmp_path) == ["run.mcap", "run.rrd", "view.rbl"]
    big = os.urandom(5 * digests.PIECE // 2)  # read in three pieces, the last a half
    (tmp_path / "extra.bin").write_bytes(big)
    assert digests.digests(tmp_path, ["extra.bin"]) == {
        "extra.bin": {"sha256": hashlib.sha256(big).hexdigest(), "bytes": len(big)}
    }


def test_an_untouched_run_verifies(run_dir, capsys):
    code, lines = _verify(run_dir, capsys)
    assert code == 0
    assert lines[:-1] == [
        f"{run_dir}/summary.json: ok (its seal)",
        f"{run_dir}/run.mcap: ok (SHA-256, MCAP CRCs)",
        f"{run_dir}/run.rrd: ok (SHA-256, rerun rrd verify)",
    ]
    assert lines[-1] == f"verify {run_dir} (run): 3 files, all ok"


@pytest.mark.parametrize("where", ["middle", "head"])
@pytest.mark.parametrize("name", RUN_FILES)
def test_a_flipped_bit_in_any_file_of_a_run_is_found_and_named(
    run_dir, tmp_path, capsys, name, where
):
    folder = _copy(run_dir, tmp_path / "run")
    _flip(folder / name, where)
    code, lines = _verify(folder, capsys)
    assert code == 1
    wrong = [ln for ln in lines if ": WRONG: " in ln]
    assert len(wrong) == 1 and wrong[0].startswith(f"{folder / name}: WRONG: "), lines
    # a summary.json that is no longer JSON leaves the logs without a digest to compare
    absent = "; 2 without a recorded digest" if "not readable JSON" in wrong[0] else ""
    assert lines[-1] == f"verify {folder} (run): 3 files, 1 wrong{absent}"


def test_a_changed_figure_in_summary_json_breaks_its_seal(run_dir, tmp_path, capsys):
    folder = _copy(run_dir, tmp_path / "run")
    text = (folder / "summary.json").read_text()
    assert '"steps": 200,' in text
    (folder / "summary.json").write_text(text.replace('"steps": 200,', '"steps": 201,'))
    code, lines = _verify(folder, capsys)
    assert code == 1
    assert lines[0] == (
        f"{folder}/summary.json: WRONG: its entries fail its seal (sha256): edited or damaged "
        "after it was written"
    )


def test_without_digests_the_crcs_still_find_a_damaged_mcap(run_dir, tmp_path, capsys):
    """A folder written before digests existed: its MCAP's own CRCs find the flip."""
    folder = _copy(run_dir, tmp_path / "old")
    summary = json.loads((folder / "summary.json").read_text())
    old = {k: v for k, v in summary.items() if k not in ("files", "sha256")}
    (folder / "summary.json").write_text(json.dumps(old, indent=2) + "\n")
    code, lines = _verify(folder, capsys)
    assert code == 0 and lines[-1].endswith("3 files, all ok; 3 without a recorded digest")
    assert "no digest: summary.json records none (written before digests existed)" in lines[1]
    _flip(folder / "run.mcap", "middle")
    code, lines = _verify(folder, capsys)
    assert code == 1
    assert lines[1] == f"{folder}/run.mcap: WRONG: MCAP: damaged: a chunk fails its CRC"


def test_a_missing_or_unfinished_log_is_wrong_and_bad_input_is_exit_2(run_dir, tmp_path, capsys):
    folder = _copy(run_dir, tmp_path / "run")
    (folder / "run.rrd").rename(folder / "run.rrd.partial")
    code, lines = _verify(folder, capsys)
    assert code == 1
    assert f"{folder}/run.rrd: WRONG: missing (its digest is in summary.json)" in lines
    assert f"{folder}/run.rrd.partial: WRONG: unfinished: its writer was stopped" in " ".join(lines)
    assert cli.main(["verify", str(tmp_path / "none")]) == 2
    (tmp_path / "empty").mkdir()
    assert cli.main(["verify", str(tmp_path / "empty")]) == 2
    assert cli.main(["verify", str(folder / "run.mcap")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"ioc-mujoco: verify: {tmp_path / 'none'}: no such folder",
        f"ioc-mujoco: verify: {tmp_path / 'empty'}: not a run, sweep, study or tune folder (no "
        "summary.json, manifest.json, run.mcap, results.csv or journal.log)",
        f"ioc-mujoco: verify: {folder / 'run.mcap'}: not a folder (give the run, sweep or study "
        "folder)",
    ]


@pytest.mark.slow  # a replay and a figure
def test_replay_and_plot_of_a_flipped_log_warn_and_go_on(run_dir, tmp_path, capsys):
    folder = _copy(run_dir, tmp_path / "run")
    _flip(folder / "run.mcap", "middle")
    warning = (
        f"ioc-mujoco: warning: {folder}/run.mcap: not the file its run wrote (its SHA-256 "
        f"differs from the one in summary.json); going on (ioc-mujoco verify {folder})"
    )
    assert cli.main(["plot", str(folder / "run.mcap"), "-o", str(tmp_path / "fig.png")]) == 0
    assert capsys.readouterr().err.splitlines()[0] == warning
    assert (tmp_path / "fig.png").stat().st_size > 0
    assert cli.main(["replay", str(folder / "run.mcap"), "--rrd", str(tmp_path / "r.rrd")]) == 0
    assert capsys.readouterr().err.splitlines()[0] == warning
    assert cli.main(["plot", str(run_dir / "run.mcap"), "-o", str(tmp_path / "ok.png")]) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.slow  # a sweep with logs
def test_a_sweep_folder_verifies_with_its_runs(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        "duration = 0.2\nseeds = [0]\n[controllers.pd]\nset = ['control.kind = \"pd\"']\n"
    )
    out = tmp_path / "sweep"
    done = subprocess.run(
        CLI + ["sweep", str(spec), "--out", str(out), "--logs", "--workers", "1"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    (run,) = (out / "runs").iterdir()
    assert set(manifest["files"]) == {
        "inputs.json",
        "results.csv",
        "results.png",
        "timings.csv",
        f"runs/{run.name}/summary.json",
    }
    code, lines = _verify(out, capsys)
    assert code == 0 and lines[-1] == f"verify {out} (sweep): 8 files, all ok"
    _flip(run / "run.rrd", "middle")
    _flip(out / "results.csv", "head")
    code, lines = _verify(out, capsys)
    assert code == 1 and lines[-1] == f"verify {out} (sweep): 8 files, 2 wrong"
    assert {ln.split(": WRONG: ")[0] for ln in lines if ": WRONG: " in ln} == {
        str(run / "run.rrd"),
        str(out / "results.csv"),
    }


@pytest.mark.slow  # a tiny study, one kind
def test_a_study_folder_verifies(tmp_path, capsys, monkeypatch):
    from ioc_mujoco.tools import study, tuning

    monkeypatch.setattr(study.protocol, "MARGINS", False)
    monkeypatch.setattr(study.protocol, "CONVERGENCE", False)
    proto = tuning.protocol(
        model=str(ROOT / "tests/data/arms/vertical.xml"), sets=("duration=1.0",)
    )
    out = tmp_path / "study"
    study.run_study(proto, out, "tiny", kinds=["pd"], progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    assert {"report.md", "results.csv", "journal.log", "scenarios/tuned_pd.toml"} <= set(
        manifest["files"]
    )
    code, lines = _verify(out, capsys)
    assert code == 0 and lines[-1] == f"verify {out} (study): 9 files, all ok"
    _flip(out / "scenarios" / "tuned_pd.toml", "middle")
    code, lines = _verify(out, capsys)
    assert code == 1
    assert [ln for ln in lines if "WRONG" in ln] == [
        f"{out}/scenarios/tuned_pd.toml: WRONG: its SHA-256 differs from the one in manifest.json"
    ]


def test_a_search_folder_has_a_manifest_only_once_its_command_ended(tmp_path, capsys):
    """tune and study hold their folder through ``tuning.claimed``: the manifest is written when
    the body ends, and removed when a resume begins, so a stopped resume leaves none."""
    from ioc_mujoco.tools import tuning

    out = tmp_path / "tune"
    one, two = '{"op_code": 0}\n', '{"op_code": 1}\n'  # journal records, as Optuna's
    with tuning.claimed(out, resume=False, overwrite=False):
        (out / tuning.JOURNAL).write_text(one)
        assert not (out / "manifest.json").exists()
    files = json.loads((out / "manifest.json").read_text())["files"]
    digest = hashlib.sha256(one.encode()).hexdigest()
    assert files == {"journal.log": {"sha256": digest, "bytes": len(one)}}
    assert _verify(out, capsys)[0] == 0
    with pytest.raises(KeyboardInterrupt), tuning.claimed(out, resume=True, overwrite=False):
        assert not (out / "manifest.json").exists()
        (out / tuning.JOURNAL).write_text(one + two)
        raise KeyboardInterrupt
    assert not (out / "manifest.json").exists()
    code, lines = _verify(out, capsys)
    assert code == 0 and lines == [
        f"{out}/journal.log: ok (no digest: the folder has no summary.json or manifest.json "
        "(its command did not finish))",
        f"verify {out} (tune): 1 file, all ok; 1 without a recorded digest",
    ]
