"""A study on a real Dask cluster: ``dask scheduler`` and ``dask worker`` processes started
apart on loopback and reached by address, a worker SIGKILLed mid-study, the scheduler
SIGKILLed mid-study and the study resumed on a new one (docs/guide/cluster.md)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from ioc_mujoco.tools.sweep import executors
from ioc_mujoco.tools.tuning.evaluator import _portable

ROOT = Path(__file__).resolve().parents[1]
VERTICAL = str(ROOT / "tests" / "data" / "arms" / "vertical.xml")
CLI = [sys.executable, "-m", "ioc_mujoco"]
# the golden tiny study's arm and budget, two kinds: about 100 runs of 6 s each
STUDY = ["study", "--model", VERTICAL, "--set", "duration=6.0", "--budget", "tiny"]
STUDY += ["--kinds", "inverse_optimal", "pd"]
FILES = ("results.csv", "report.md")


def _dask_cli() -> str:
    """The ``dask`` command of this interpreter's environment (or on PATH); skip without it."""
    pytest.importorskip("distributed")
    here = Path(sys.executable).parent / "dask"
    found = str(here) if here.exists() else shutil.which("dask")
    if found is None:
        pytest.skip("the dask command line (package distributed) is not installed")
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A scheduler and workers, each a process of its own, on loopback."""

    def __init__(self, tmp: Path):
        self.dask, self.tmp = _dask_cli(), tmp
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []

    def _start(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "ab")  # noqa: SIM115 - closed with the process
        # cwd elsewhere: a worker finds the arm by the absolute path the study sends
        p = subprocess.Popen([self.dask, *args], stdout=log, stderr=log, cwd=self.tmp)
        log.close()
        self.procs.append(p)
        return p

    def scheduler(self) -> str:
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.sched = self._start(
            ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            f"scheduler-{port}",
        )
        return self.address

    def worker(self) -> subprocess.Popen:
        # --no-nanny: the process killed is the worker itself, not a nanny that restarts it
        name = f"worker-{len(self.workers)}"
        args = ["worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
        w = self._start([*args, "--name", name], name)
        w.name = name
        self.workers.append(w)
        return w

    def wait_for(self, n: int) -> None:
        from distributed import Client

        self.client = Client(self.address, timeout=60)  # the test's view of the scheduler
        self.client.wait_for_workers(n, timeout=60)

    def busy(self, worker: subprocess.Popen) -> bool:
        """Whether the scheduler has handed tasks to this worker."""
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        names = {a: w.get("name") for a, w in info.items()}
        return any(names.get(a) == worker.name and t for a, t in self.client.processing().items())

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close(timeout=5)
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            p.wait(timeout=30)


@contextmanager
def cluster(tmp: Path, workers: int):
    c = Cluster(tmp)
    try:
        c.scheduler()
        for _ in range(workers):
            c.worker()
        c.wait_for(workers)
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> dict[str, bytes]:
    """The tiny study on the local executor: the bytes the cluster must give."""
    out = tmp_path_factory.mktemp("local") / "study"
    subprocess.run(CLI + STUDY + ["--out", str(out)], check=True, capture_output=True)
    return {f: (out / f).read_bytes() for f in FILES}


def _study(out: Path, address: str, *more: str) -> subprocess.Popen:
    args = CLI + STUDY + ["--out", str(out), "--executor", address.replace("tcp", "dask"), *more]
    return subprocess.Popen(args, stderr=subprocess.PIPE, text=True)


def _until(what, timeout: float = 60.0, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not what():
        assert proc is None or proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, f"timed out waiting for {what.__doc__}"
        time.sleep(0.05)


@pytest.mark.slow  # real processes and whole studies, about 40 s each
def test_a_worker_killed_mid_study_loses_nothing(tmp_path, local):
    with cluster(tmp_path, 2) as c:
        out = tmp_path / "study"
        proc = _study(out, c.address)
        victim = c.workers[0]
        _until(lambda: c.busy(victim), proc=proc)
        os.kill(victim.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=240)
        assert victim.wait(timeout=10) == -signal.SIGKILL
        assert proc.returncode == 0, err
        assert "Traceback" not in err
    for f in FILES:
        assert (out / f).read_bytes() == local[f], f


@pytest.mark.slow
def test_a_lost_scheduler_ends_the_study_in_one_line_and_resume_finishes_it(tmp_path, local):
    out = tmp_path / "study"
    with cluster(tmp_path, 2) as c:
        proc = _study(out, c.address)
        _until(lambda: c.busy(c.workers[0]) or c.busy(c.workers[1]), proc=proc)
        time.sleep(1.0)  # some trials told to the journal
        c.client.close(timeout=5)  # the test's own client would log its lost connection
        c.client = None
        c.sched.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=120)
        ended = time.monotonic() - t0
        lost = c.address
    lines = err.strip().splitlines()
    assert proc.returncode == 2, err
    assert lines[-1] == (
        f"ioc-mujoco: study: lost the Dask scheduler at {lost}; what was finished is kept: "
        "start a scheduler and workers again and rerun the command with --resume"
    ), err
    # the line is the only one that is not the study's own progress
    assert all(line.startswith(("study ", "  ")) for line in lines[:-1]), err
    assert ended < 20, ended  # at once, not after Dask's 30 s of reconnection attempts
    assert not (out / "report.md").exists()
    with cluster(tmp_path, 1) as c:  # a new scheduler (another port) and one worker
        proc = _study(out, c.address, "--resume")
        _, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err
    for f in FILES:
        assert (out / f).read_bytes() == local[f], f


# The fast tier's share: DaskCluster's bookkeeping against a stand-in for Dask's client


class _Future:
    def __init__(self, value, error=None):
        self.value, self.error = value, error

    def result(self):
        if self.error is not None:
            raise self.error
        return self.value


class _Client:
    """Tasks that end last first; the first attempt at item 1 dies with its workers."""

    def __init__(self, fail):
        self.submitted: list = []
        self.fail = fail

    def submit(self, fn, *item, pure=True):
        assert pure is False
        self.submitted.append(item)
        error = self.fail(item, self.submitted.count(item))
        return _Future(fn(*item), error)


class _AsCompleted:
    def __init__(self, futures):
        self.queue = list(reversed(futures))

    def __iter__(self):
        while self.queue:
            yield self.queue.pop(0)

    def add(self, fut):
        self.queue.append(fut)


def _cluster(monkeypatch, fail) -> executors.DaskCluster:
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "as_completed", _AsCompleted)
    c = object.__new__(executors.DaskCluster)
    c.what, c.address, c.gone, c.cluster = "study", "tcp://10.0.0.1:8786", False, None
    c.client = _Client(fail)
    return c


def test_results_are_placed_by_index_and_a_killed_workers_task_runs_again(monkeypatch):
    from distributed.scheduler import KilledWorker

    def fail(item, attempt):
        return KilledWorker("t", "w", 3) if item == (1,) and attempt == 1 else None

    c = _cluster(monkeypatch, fail)
    assert c.map(lambda x: 10 * x, [(0,), (1,), (2,), (3,)]) == [0, 10, 20, 30]
    assert c.client.submitted == [(0,), (1,), (2,), (3,), (1,)]


def test_a_task_that_kills_every_worker_ends_after_the_resubmissions(monkeypatch):
    from distributed.scheduler import KilledWorker

    c = _cluster(monkeypatch, lambda item, attempt: KilledWorker("t", "w", 3))
    with pytest.raises(KilledWorker):
        c.map(lambda x: x, [(0,)])
    assert len(c.client.submitted) == 1 + executors.RESUBMITS


def test_a_lost_scheduler_is_one_line(monkeypatch):
    from distributed.client import FutureCancelledError

    lost = FutureCancelledError("t", "scheduler-connection-lost")
    c = _cluster(monkeypatch, lambda item, attempt: lost if item == (2,) else None)
    with pytest.raises(executors.ClusterLost) as exc:
        c.map(lambda x: x, [(0,), (1,), (2,)])
    assert str(exc.value) == (
        "study: lost the Dask scheduler at tcp://10.0.0.1:8786; what was finished is kept: "
        "start a scheduler and workers again and rerun the command with --resume"
    )
    assert c.gone and isinstance(exc.value, executors.UserError)  # the CLI's exit 2


def test_a_relative_arm_path_reaches_a_worker_absolute(monkeypatch):
    monkeypatch.chdir(ROOT)
    data = {"plant": {"model": "tests/data/arms/vertical.xml", "kind": "mujoco"}, "seed": 0}
    out = _portable(data)
    assert out["plant"] == {"model": VERTICAL, "kind": "mujoco"} and out["seed"] == 0
    assert data["plant"]["model"] == "tests/data/arms/vertical.xml"  # the caller's is kept
    shipped = {"plant": {"model": "seven_joint_arm"}}
    assert _portable(shipped) == shipped
