"""Resumes that know their inputs, and torn state repaired or refused.

A sweep's, a study's or a tune's ``DIR/inputs.json`` holds the SHA-256 of every file its
results depend on and its settings: ``--resume`` with any of them changed is refused in one
line naming it, and nothing in DIR changes. A torn last line of a journal (``partial.jsonl``,
``journal.log``) or of ``results.csv`` is dropped with one note and the resume goes on to the
same bytes; a garbage one is refused in one line and left byte for byte as it was.
"""

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from ioc_mujoco import cli
from ioc_mujoco.logs import outdir
from ioc_mujoco.tools import inputs, tuning

ROOT = Path(__file__).resolve().parents[1]
VERTICAL = ROOT / "tests" / "data" / "arms" / "vertical.xml"


def digests(folder: Path) -> dict[str, str]:
    """Every file of a folder but its lock: relative path -> sha256."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != outdir.LOCK_NAME
    }


def main(argv, capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


def refused(argv, capsys, says: str, folder: Path) -> str:
    """The command is refused in one line that says ``says``; ``folder`` is unchanged."""
    before = digests(folder)
    code, err = main(argv, capsys)
    assert code == 2 and len(err) == 1, err
    assert says in err[0], err[0]
    assert digests(folder) == before
    return err[0]


# ---------------------------------------------------------------------------- sweeps

SPEC = """
name = "inputs"
duration = 0.2
seeds = [0]
[controllers]
pd = {{ scenario = "{scenario}" }}
[grid]
"plant.payload_mass" = [0.0, 0.5]
"""


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """A sweep of a user's scenario file (its base a second file, its chain a chain file).
    Tests that change a file put it back; a refused resume changes nothing in the folder."""
    tmp_path = tmp_path_factory.mktemp("sweep")
    chain = tmp_path / "chain.toml"
    chain.write_text((ROOT / "src/ioc_mujoco/chains/lab.toml").read_text())
    base = tmp_path / "base.toml"
    base.write_text(f'base = "tuned_pd"\nchain = "{chain}"\n')
    scenario = tmp_path / "x.toml"
    scenario.write_text(f'base = "{base}"\n[plant]\npayload_mass = 0.1\n')
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(scenario=scenario))
    out = tmp_path / "out"
    assert cli.main([str(a) for a in ["sweep", spec, "--out", out, "--workers", "1"]]) == 0
    return spec, out


@pytest.fixture
def restored(request):
    """Files that a test changes, put back as they were after it."""
    kept: dict[Path, bytes] = {}
    yield lambda path: kept.setdefault(path, path.read_bytes())
    for path, data in kept.items():
        path.write_bytes(data)


def _resume(spec, out):
    return ["sweep", spec, "--out", out, "--workers", "1", "--resume"]


def test_a_sweep_records_the_digests_of_its_inputs(sweep_dir):
    spec, out = sweep_dir
    record = json.loads((out / inputs.NAME).read_text())
    files = {Path(p).name: (v["what"], v["sha256"]) for p, v in record["files"].items()}
    for name, what in [
        ("spec.toml", "spec file"),
        ("x.toml", "scenario file"),
        ("base.toml", "scenario file"),
        ("tuned_pd.toml", "scenario file"),  # the shipped base of base.toml
        ("chain.toml", "chain file"),
        ("two_link_planar.xml", "model file"),
    ]:
        path = next(p for p in record["files"] if Path(p).name == name)
        assert files[name] == (what, inputs.sha256(Path(path))), name


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("x.toml", "scenario file"),
        ("base.toml", "scenario file"),
        ("chain.toml", "chain file"),
        ("spec.toml", "spec file"),
    ],
)
def test_a_sweep_resume_with_a_changed_input_file_is_refused(
    sweep_dir, capsys, restored, name, what
):
    spec, out = sweep_dir
    changed = spec.parent / name
    restored(changed)
    old = inputs.sha256(changed)
    with open(changed, "a") as f:
        f.write("# one more line\n")
    new = inputs.sha256(changed)
    line = refused(_resume(spec, out), capsys, f"the {what} ", out)
    assert line.startswith("ioc-mujoco: sweep --resume: the ") and "--overwrite" in line
    assert f"{name} changed since the sweep began (sha256 {old[:12]}... -> {new[:12]}...)" in line


def test_a_sweep_resume_with_the_same_inputs_goes_on(sweep_dir, capsys):
    spec, out = sweep_dir
    before = (out / "results.csv").read_bytes()
    code, err = main(_resume(spec, out), capsys)
    assert code == 0 and "2 already done" in "\n".join(err)
    assert (out / "results.csv").read_bytes() == before


def test_a_sweep_begun_without_a_record_resumes_with_a_note(sweep_dir, capsys, restored):
    spec, out = sweep_dir
    record = restored(out / inputs.NAME)
    (out / inputs.NAME).unlink()  # a folder of a version that kept none
    before = (out / "results.csv").read_bytes()
    code, err = main(_resume(spec, out), capsys)
    notes = [line for line in err if "holds no record of its sweep's inputs" in line]
    assert code == 0 and len(notes) == 1
    assert (out / "results.csv").read_bytes() == before
    assert (out / inputs.NAME).read_bytes() == record  # kept from now on


def test_a_sweep_resume_with_a_changed_model_file_is_refused(tmp_path, capsys):
    model = tmp_path / "arm.xml"
    shutil.copy(VERTICAL, model)
    spec = tmp_path / "spec.toml"
    spec.write_text(f'model = "{model}"\n' + SPEC.format(scenario="default").split("[grid]")[0])
    out = tmp_path / "out"
    assert main(["sweep", spec, "--out", out, "--workers", "1"], capsys)[0] == 0
    model.write_text(model.read_text().replace("<mujoco", "<mujoco ", 1))  # the same arm
    refused(_resume(spec, out), capsys, "the model file ", out)


# ---------------------------------------------------------------------------- tunes

TUNE = ["--set", "duration=1.0", "--kind", "pd", "--tunings", "nominal", "--workers", "1"]


def _tune(out, model=VERTICAL, *extra):
    return ["tune", "--model", model, *TUNE, "--trials", "3", "--batch", "3", "--out", out, *extra]


@pytest.fixture(scope="module")
def tune_dir(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("tune")
    model = tmp_path / "vertical.xml"
    shutil.copy(VERTICAL, model)
    out = tmp_path / "tune"
    assert cli.main([str(a) for a in _tune(out, model)]) == 0
    return model, out


def test_a_tune_resume_with_another_set_or_seed_is_refused(tune_dir, capsys):
    model, out = tune_dir
    argv = _tune(out, model, "--resume")
    other = [a if a != "duration=1.0" else "duration=2.0" for a in argv]
    refused(
        other, capsys, "--set changed since the tune began ([duration=1.0] -> [duration=2.0])", out
    )
    refused(argv + ["--seed", "4"], capsys, "--seed changed since the tune began (0 -> 4)", out)


def test_a_tune_resume_with_another_model_of_the_same_name_is_refused(tune_dir, capsys, restored):
    model, out = tune_dir
    restored(model)
    text = model.read_text()
    assert 'mass="' in text
    model.write_text(text.replace('mass="', 'mass="1', 1))  # another arm, the same file name
    refused(_tune(out, model, "--resume"), capsys, "the model file ", out)


# ---------------------------------------------------------------------------- studies


def test_a_study_resume_with_another_set_is_refused(tmp_path, capsys, monkeypatch):
    """A study stopped in its first search, resumed under another duration: refused before
    any search runs."""
    out = tmp_path / "study"

    def stop(*args, **kw):
        raise KeyboardInterrupt

    argv = ["study", "--model", VERTICAL, "--set", "duration=1.0", "--budget", "tiny"]
    argv += ["--kinds", "pd", "--out", out]
    with monkeypatch.context() as m:
        m.setattr(tuning, "tune", stop)
        assert main(argv, capsys)[0] == 130
    assert (out / inputs.NAME).exists()
    other = [a if a != "duration=1.0" else "duration=6.0" for a in argv]
    line = refused(other + ["--resume"], capsys, "study --resume: --set changed", out)
    assert line.endswith("start anew with --overwrite")


# ------------------------------------------------------------------ torn or garbage files


def test_a_torn_last_record_is_dropped_and_the_file_cut_back(tmp_path, capsys):
    path = tmp_path / "j.jsonl"
    whole = b'{"run_id": "a"}\n{"run_id": "b"}\n'
    path.write_bytes(whole + b'{"run_id": "c", "rms')
    ok = lambda r: "run_id" in r  # noqa: E731
    assert outdir.complete_records(path, "a row", ok) == [{"run_id": "a"}, {"run_id": "b"}]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dropped its torn last line (20 bytes" in err[0]
    assert path.read_bytes() == whole  # what is appended next starts a line of its own
    path.write_bytes(whole + b'{"run_id": "c"}')  # whole but for its newline: kept
    assert len(outdir.complete_records(path, "a row", ok)) == 3
    assert path.read_bytes() == whole + b'{"run_id": "c"}\n'


@pytest.mark.parametrize(
    "garbage",
    [b"\xff\xfe\x00garbage\n", b'{"run_id": "a"}\nnot json\n', b'{"other": 1}\n', b"PK\x03\x04"],
    ids=["not_utf8", "not_json", "wrong_records", "binary_no_newline"],
)
def test_a_garbage_journal_is_refused_and_left_as_it_is(tmp_path, garbage):
    path = tmp_path / "j.jsonl"
    path.write_bytes(garbage)
    with pytest.raises(outdir.OutputError, match="is left as it is"):
        outdir.complete_records(path, "a row", lambda r: "run_id" in r)
    assert path.read_bytes() == garbage


SMALL = """
name = "torn"
duration = 0.2
seeds = [0]
[controllers]
pd = { scenario = "tuned_pd" }
[grid]
"plant.payload_mass" = [0.0, 0.5, 1.0]
"""


@pytest.fixture(scope="module")
def whole_sweep(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("whole")
    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL)
    out = tmp_path / "whole"
    assert cli.main([str(a) for a in ["sweep", spec, "--out", out, "--workers", "1"]]) == 0
    return spec, out


def _journal_of(whole: Path, cut: Path, rows: int) -> bytes:
    """A sweep folder as a kill left it: ``rows`` whole rows in its journal, no results.csv."""
    import csv

    cut.mkdir()
    shutil.copy(whole / inputs.NAME, cut / inputs.NAME)
    with open(whole / "results.csv", newline="") as f:
        lines = [json.dumps(r) + "\n" for r in list(csv.DictReader(f))[:rows]]
    return "".join(lines).encode()


def test_a_sweep_resume_drops_a_torn_journal_line_and_ends_in_the_same_bytes(
    whole_sweep, tmp_path, capsys
):
    spec, whole = whole_sweep
    cut = tmp_path / "cut"
    rows = _journal_of(whole, cut, 2)
    torn = rows.splitlines(keepends=True)[1][:25]  # the second row cut short
    (cut / "partial.jsonl").write_bytes(rows.splitlines(keepends=True)[0] + torn)
    code, err = main(_resume(spec, cut), capsys)
    assert code == 0, err
    notes = [line for line in err if "dropped its torn last line" in line]
    assert len(notes) == 1 and "partial.jsonl" in notes[0] and "1 already done" in "\n".join(err)
    assert (cut / "results.csv").read_bytes() == (whole / "results.csv").read_bytes()


@pytest.mark.parametrize(
    ("name", "garbage", "says"),
    [
        ("partial.jsonl", b"\x89PNG\r\n\x1a\n\x00\x00", "is not a row of a sweep"),
        ("results.csv", b"index,run_id\xff\n", "not UTF-8"),
        ("results.csv", b"a,b,c\n1,2,3\n", "its header is not index, run_id"),
        ("results.csv", None, "has 3 fields"),
        ("inputs.json", b"\xff\x00{", "not a record of a sweep's inputs"),
    ],
    ids=["journal_binary", "csv_not_utf8", "csv_header", "csv_row_width", "inputs_garbage"],
)
def test_a_sweep_resume_refuses_a_garbage_file(whole_sweep, tmp_path, capsys, name, garbage, says):
    spec, whole = whole_sweep
    out = tmp_path / "out"
    shutil.copytree(whole, out)
    if garbage is None:  # a row of three fields in the middle of the file
        lines = (out / "results.csv").read_bytes().splitlines(keepends=True)
        garbage = b"".join([lines[0], b"1,2,3\r\n", *lines[1:]])
    (out / name).write_bytes(garbage)
    refused(_resume(spec, out), capsys, says, out)


def test_a_torn_last_row_of_results_csv_is_redone(whole_sweep, tmp_path, capsys):
    spec, whole = whole_sweep
    cut = tmp_path / "cut"
    shutil.copytree(whole, cut)
    data = (whole / "results.csv").read_bytes()
    (cut / "results.csv").write_bytes(data[:-40])  # the last row cut short
    code, err = main(_resume(spec, cut), capsys)
    assert code == 0, err
    assert any("dropped its torn last row" in line for line in err) and "2 already done" in (
        "\n".join(err)
    )
    assert (cut / "results.csv").read_bytes() == data


def test_a_tune_resume_drops_a_torn_journal_line_and_ends_in_the_same_winner(
    tune_dir, tmp_path, capsys
):
    model, whole = tune_dir
    cut = tmp_path / "cut"
    shutil.copytree(whole, cut)
    data = (whole / tuning.JOURNAL).read_bytes()
    (cut / tuning.JOURNAL).write_bytes(data[:-7])  # its last record cut short
    code, err = main(_tune(cut, model, "--resume"), capsys)
    assert code == 0, err
    notes = [line for line in err if "dropped its torn last line" in line]
    assert len(notes) == 1 and tuning.JOURNAL in notes[0]
    journal = (cut / tuning.JOURNAL).read_bytes()
    assert journal.endswith(b"\n") and all(json.loads(x) for x in journal.splitlines())
    assert (cut / "tuned_pd.toml").read_bytes() == (whole / "tuned_pd.toml").read_bytes()


def test_a_tune_resume_refuses_a_garbage_journal(tune_dir, tmp_path, capsys):
    model, whole = tune_dir
    out = tmp_path / "out"
    shutil.copytree(whole, out)
    (out / tuning.JOURNAL).write_bytes(b"\x00\x01\x02 not a journal\n")
    refused(_tune(out, model, "--resume"), capsys, "journal.log: line 1 is not a record", out)


def test_a_models_included_files_are_among_its_inputs(tmp_path):
    shutil.copytree(ROOT / "tests" / "data" / "arms", tmp_path / "arms")
    model = tmp_path / "arms" / "included.xml"
    first = inputs.Inputs()
    first.model(model)
    part = str((tmp_path / "arms" / "parts" / "links.xml").resolve())
    assert set(first.files) == {str(model.resolve()), part}
    links = Path(part)
    links.write_text(links.read_text().replace("<body", "<body ", 1))  # the same file names
    second = inputs.Inputs()
    second.model(model)
    change = inputs.difference(first.record(), second.record(), "study")
    assert change.startswith("the model file ") and "links.xml changed since the study began" in (
        change
    )


def test_a_tune_resume_removes_the_journal_lock_a_killed_tune_left(tune_dir, tmp_path, capsys):
    model, whole = tune_dir
    out = tmp_path / "out"
    shutil.copytree(whole, out)
    (out / "journal.log.lock").symlink_to("journal.log")  # Optuna's lock, held when killed
    code, err = main(_tune(out, model, "--resume"), capsys)
    assert code == 0, err
    assert not (out / "journal.log.lock").is_symlink()
    assert (out / "tuned_pd.toml").read_bytes() == (whole / "tuned_pd.toml").read_bytes()
