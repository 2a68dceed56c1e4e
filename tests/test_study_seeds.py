"""A study's spread: Wilcoxon's signed-rank test, unfinished searches, generation-sized budgets
and restarts, and --seeds K."""

import importlib
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ioc_mujoco.tools.study import stats

ROOT = Path(__file__).resolve().parents[1]
VERTICAL = str(ROOT / "tests" / "data" / "arms" / "vertical.xml")
SHORT = ("duration=6.0",)  # the objective's window is clipped to [5, 6] s: a test's seconds

# two-sided alpha = 0.05: the largest T that is significant, n = 6 .. 25 (the published table
# of Wilcoxon's critical values, e.g. Siegel & Castellan, Table H)
CRITICAL = {6: 0, 7: 2, 8: 3, 9: 5, 10: 8, 11: 10, 12: 13, 13: 17, 14: 21, 15: 25, 16: 29}
CRITICAL |= {17: 34, 18: 40, 19: 46, 20: 52, 21: 58, 22: 65, 23: 73, 24: 81, 25: 89}


@pytest.mark.parametrize("n", [1, 2, 5, 10, 20, 25])
def test_the_null_distribution_is_symmetric_and_counts_every_sign_pattern(n):
    counts = stats.null_counts(n)
    assert len(counts) == n * (n + 1) // 2 + 1
    assert sum(int(c) for c in counts) == 2**n
    assert list(counts) == list(counts[::-1])
    if n == 5:  # subsets of {1..5} by their sum, counted by hand
        assert [int(c) for c in counts] == [1, 1, 1, 2, 2, 3, 3, 3, 3, 3, 3, 2, 2, 1, 1, 1]


@pytest.mark.parametrize("n", sorted(CRITICAL))
def test_the_exact_p_value_meets_the_published_critical_values(n):
    t = CRITICAL[n]
    assert stats.exact_p(t, n) <= 0.05 < stats.exact_p(t + 1, n)
    # either tail: T+ = n(n+1)/2 - T is the same test
    assert stats.exact_p(n * (n + 1) / 2 - t, n) == stats.exact_p(t, n)


def test_small_cases_by_hand():
    # five positive differences: T- = 0, the one pattern of 32 in each tail
    r = stats.signed_rank([1, 2, 3, 4, 5], [0, 0, 0, 0, 0])
    assert (r.n, r.t_plus, r.t_minus, r.exact) == (5, 15.0, 0.0, True)
    assert r.p == 2 / 32
    # n = 10, T = 8: P(W <= 8) = 25 / 1024
    assert stats.exact_p(8, 10) == 2 * 25 / 1024
    # zeros dropped (Wilcoxon): the same test as without them
    z = stats.signed_rank([1, 2, 3, 0, 4, 5], [0, 0, 0, 0, 0, 0])
    assert (z.n, z.p) == (5, r.p)
    # differences 1, -2, 3, 4: T- = 2 (rank 2); P(W <= 2) = 3/16 (sums 0, 1, 2)
    h = stats.signed_rank([1, -2, 3, 4], [0, 0, 0, 0])
    assert (h.t_plus, h.t_minus, h.p) == (8.0, 2.0, 2 * 3 / 16)
    assert stats.signed_rank([1, 2], [1, 2]).p == 1.0  # nothing left


def test_ties_take_average_ranks_and_the_normal_approximation():
    assert list(stats.ranks(np.array([3.0, 1.0, 3.0, 2.0]))) == [3.5, 1.0, 3.5, 2.0]
    # |d| = 1, 2, 2, 4, 5, 6: ranks 1, 2.5, 2.5, 4, 5, 6; T+ = 16, T- = 5 (the -5)
    r = stats.signed_rank([1, 2, 2, 4, -5, 6], [0] * 6)
    assert (r.t_plus, r.t_minus, r.exact) == (16.0, 5.0, False)
    var = 6 * 7 * 13 / 24 - (2**3 - 2) / 48  # one pair of ties
    z = (16 - 6 * 7 / 4) / math.sqrt(var)
    assert r.p == pytest.approx(math.erfc(z / math.sqrt(2)), rel=1e-12)
    assert r.p == pytest.approx(0.2476, abs=1e-4)


def test_above_25_pairs_the_normal_approximation():
    d = np.arange(1, 31, dtype=float)
    d[:8] *= -1  # ranks 1..8 negative: T- = 36
    r = stats.signed_rank(d, np.zeros(30))
    assert not r.exact and r.t_minus == 36
    z = (r.t_plus - 30 * 31 / 4) / math.sqrt(30 * 31 * 61 / 24)
    assert r.p == pytest.approx(math.erfc(abs(z) / math.sqrt(2)))
    assert r.p < 1e-3


def test_a_diverged_case_ranks_above_every_finite_difference():
    inf = math.inf
    r = stats.signed_rank([inf, 1.0, 2.0, 3.0, inf], [0.0, 0.0, 0.0, 0.0, inf])
    assert r.n == 4 and r.t_plus == 10 and r.p == 2 / 16  # the pair both diverged: dropped
    assert stats.signed_rank([-inf, 1.0, 2.0], [0.0] * 3).t_minus == 3


def _search(values):
    return SimpleNamespace(trials=[SimpleNamespace(value=v, system_attrs={}) for v in values])


def test_a_search_still_improving_is_unfinished_and_the_verdict_leaves_it_out():
    from ioc_mujoco.tools.study import protocol as sp
    from ioc_mujoco.tools.study import report
    from ioc_mujoco.tools.study.protocol import Entry

    flat = _search([-3.0, -3.5, -4.0, -4.0, -4.0, -4.002, -4.004, -4.005])
    moving = _search([-3.0, -3.1, -3.2, -3.3, -3.4, -3.5, -3.55, -3.5 - math.log10(1.8)])
    assert not sp.unfinished(sp.convergence(flat))
    c = sp.convergence(moving)
    assert sp.unfinished(c) and 10 ** c["gain"] == pytest.approx(1.8)
    marks = {
        ("inverse_optimal", False): sp.convergence(flat),
        ("inverse_optimal", True): c,
        ("pd", False): sp.convergence(flat),
        ("pd", True): sp.convergence(flat),
    }
    late = report._late(marks)
    assert list(late) == [("inverse_optimal", "robust")]
    entries = [
        Entry("neural (start)", "inverse_optimal", "start", ()),
        Entry("neural (nominal)", "inverse_optimal", "nominal", ()),
        Entry("neural (robust)", "inverse_optimal", "robust", ()),
        Entry("PD (nominal)", "pd", "nominal", ()),
        Entry("PD (robust)", "pd", "robust", ()),
    ]
    cases = ["a", "b", "c"]
    tab = {(e.name, k): 1.0 + i for i, e in enumerate(entries) for k in cases}
    text = report.verdict(None, entries, tab, cases, [], late)
    robust = [s for s in text if "Robust" in s]
    assert robust == [
        "- **Robust tunings, unfinished searches.** neural (robust): unfinished (its last "
        "quarter gained a factor 1.8), left out of the ranking."
    ]
    assert any(s.startswith("- **Nominal tunings.** The neural controller's") for s in text)
    # with every rival unfinished, no ranking at all
    alone = report.verdict(None, entries, tab, cases, [], {("pd", "nominal"): 1.5})
    nominal = [s for s in alone if s.startswith("- **Nominal tunings.**")]
    assert nominal == [
        "- **Nominal tunings.** The neural controller's median worst-joint error over the 3 "
        "test cases is 2 mrad; no other nominal search has finished, so there is no ranking."
    ]
    # the paired tests' verdict ranks only finished searches
    from ioc_mujoco.tools.study.paired import paired_verdict

    line = paired_verdict(entries, [tab], cases, late)[0]
    assert "robust: " not in line and "nominal: " in line


def test_the_convergence_figure_repeats_its_bytes(tmp_path):
    from ioc_mujoco.tools.study.report import convergence_figure

    by_seed = {
        0: {("pd", False): _search([-1.0, -2.0, -2.5]), ("pd", True): _search([-1.0, -1.5])},
        1: {("pd", False): _search([-1.2, -1.3, -3.0]), ("pd", True): _search([-0.5, -2.0])},
    }
    a = convergence_figure(tmp_path / "a.png", by_seed, "arm").read_bytes()
    b = convergence_figure(tmp_path / "b.png", by_seed, "arm").read_bytes()
    assert a == b and a.startswith(b"\x89PNG") and b"matplotlib" not in a


def test_the_budget_is_generations_of_each_dimensions_population():
    from ioc_mujoco.tools import tuning
    from ioc_mujoco.tools.study import protocol as sp

    assert [tuning.population(d) for d in (1, 2, 3, 11, 21)] == [4, 6, 7, 11, 13]
    proto = tuning.protocol(model=VERTICAL, sets=SHORT)
    got = {k: sp.budget_of(proto, "small", k) for k in ("inverse_optimal", "pd", "pid")}
    got["computed_torque"] = sp.budget_of(proto, "full", "computed_torque")
    # (dimension, population, nominal trials: 1 start + G λ, robust: 2 starts + G λ)
    assert {k: (b["d"], b["popsize"], b["trials"], b["robust"]) for k, b in got.items()} == {
        "inverse_optimal": (11, 11, 1 + 20 * 11, 2 + 10 * 11),
        "pd": (2, 6, 1 + 20 * 6, 2 + 10 * 6),
        "pid": (3, 7, 1 + 20 * 7, 2 + 10 * 7),
        "computed_torque": (1, 4, 1 + 80 * 4, 2 + 30 * 4),
    }
    tiny = sp.budget_of(proto, "tiny", "inverse_optimal")
    assert (tiny["popsize"], tiny["trials"], tiny["robust"], tiny["batch"]) == (None, 4, 2, 4)


def _trial(value, run, gen):
    key = "cma:generation" if run == 0 else f"cma-r{run}:generation"
    return SimpleNamespace(value=value, system_attrs={key: gen})


def test_a_run_restarts_when_its_last_generations_stalled():
    from ioc_mujoco.tools import tuning

    stall, lam = tuning.STALL, 2
    start = [SimpleNamespace(value=-1.0, system_attrs={})]
    gens = [[-1.0 - g, -1.5 - g] for g in range(3)]  # improving by 1 each generation
    gens += [[-3.5 - 0.001 * g, -3.0] for g in range(stall)]  # then less than 0.01
    trials = start + [_trial(v, 0, g) for g, vs in enumerate(gens) for v in vs]
    assert tuning.restart_state(trials, lam) == (0, True)
    assert tuning.restart_state(trials[: -2 * stall + 2], lam) == (0, False)  # too few yet
    # the restart's generations are twice as large: a half one is not complete
    later = trials + [_trial(-3.6, 1, 0), _trial(-3.7, 1, 0)]
    assert tuning.restart_state(later, lam) == (1, False)


def test_a_generation_sized_search_runs_its_starts_then_generations():
    pytest.importorskip("cmaes")
    from ioc_mujoco.tools import tuning
    from ioc_mujoco.tools.tuning import run_of as _run_of

    proto = tuning.protocol(model=VERTICAL, sets=SHORT)
    lam = tuning.population(proto.dimensions("pd"))
    other = {"w": 5.0, "zeta": 0.7}
    assert set(other) == set(proto.start("pd"))
    st = tuning.tune("pd", False, 2 + 3 * lam, progress=False, proto=proto, popsize=lam)
    st2 = tuning.tune(
        "pd", False, 2 + 3 * lam, progress=False, proto=proto, popsize=lam, starts=[other]
    )
    assert st.user_attrs["config"]["popsize"] == lam
    runs = [_run_of(t) for t in st2.trials]
    assert runs[:2] == [None, None]  # the starts: the derived design, then the one given
    assert st2.trials[0].params == pytest.approx(proto.start("pd"))
    assert st2.trials[1].params == other
    assert runs[2:] == [(0, g) for g in range(3) for _ in range(lam)]
    assert len(st.trials) == 2 + 3 * lam and _run_of(st.trials[1]) == (0, 0)


@pytest.mark.slow  # a study of two seeds, 30 s
def test_two_seeds_give_two_searches_per_kind_and_their_spread(tmp_path, capsys):
    optuna = pytest.importorskip("optuna")
    from ioc_mujoco import cli
    from ioc_mujoco.tools import study, tuning

    out = tmp_path / "s"
    argv = ["study", "--model", VERTICAL, "--set", SHORT[0], "--budget", "tiny"]
    argv += ["--kinds", "inverse_optimal", "pd", "--seeds", "2", "--out", str(out)]
    assert cli.main(argv) == 0, capsys.readouterr().err
    names = optuna.study.get_all_study_names(
        optuna.storages.JournalStorage(
            optuna.storages.journal.JournalFileBackend(str(out / "journal.log"))
        )
    )
    assert sorted(names) == sorted(
        f"{k}-{t}-seed{s}"
        for k in ("inverse_optimal", "pd")
        for t in ("nominal", "robust")
        for s in (0, 1)
    )
    for s in (0, 1):
        assert sorted(p.name for p in (out / "scenarios" / f"seed-{s}").iterdir()) == [
            "tuned.toml",
            "tuned_pd.toml",
            "tuned_pd_robust.toml",
            "tuned_robust.toml",
        ]
    rows = study.read_rows(out / "results.csv")
    runs = sum(len(c.seeds) for c in tuning.protocol(model=VERTICAL, sets=SHORT).test_set())
    assert len(rows) == runs * (1 + 2 * 4)  # the start once, four winners per seed
    assert {r["search_seed"] for r in rows} == {None, 0, 1}
    text = (out / "report.md").read_text()
    pd = [
        r["worst_rms_mrad"]
        for r in rows
        if r["controller"] == "PD (nominal)" and r["case"] == "nominal"
    ]
    lo, hi = sorted(pd)
    assert f"| nominal | 0.0237 | 0.0237 | {study._fmt((lo + hi) / 2)} |" in text
    assert "## Paired tests" in text and "| pair | p on each seed (lower) |" in text
    assert "neural (nominal) – PD (nominal) |" in text
    assert "median over the cases" in text and "[" in text.split("## Tuning")[1]
    assert "PD (nominal), seed 1 |" in text and (out / "convergence.png").exists()


@pytest.mark.slow  # three searches of 49 trials, 10 s
def test_a_resumed_search_restarts_where_a_whole_one_does(tmp_path, monkeypatch):
    pytest.importorskip("cmaes")
    from ioc_mujoco.tools import tuning
    from ioc_mujoco.tools.tuning import run_of as _run_of

    tp = importlib.import_module("ioc_mujoco.tools.tuning.protocol")  # the name is a function's

    class Interrupting(tuning.Evaluator):
        calls = 0

        def __call__(self, *args, **kw):
            self.calls += 1
            if self.calls == 5:  # in the middle of the search, as by Ctrl-C
                raise KeyboardInterrupt
            return super().__call__(*args, **kw)

    monkeypatch.setattr(tp, "STALL", 1)  # restart after one idle generation
    proto = tuning.protocol(model=VERTICAL, sets=SHORT)
    lam = tuning.population(proto.dimensions("pd"))
    args = dict(kind="pd", robust=False, trials=1 + 8 * lam, progress=False, proto=proto)
    whole = tuning.tune(**args, popsize=lam, journal=tmp_path / "a.log")
    with pytest.raises(KeyboardInterrupt):
        tuning.tune(**args, popsize=lam, journal=tmp_path / "b.log", evaluator=Interrupting())
    resumed = tuning.tune(**args, popsize=lam, journal=tmp_path / "b.log")
    runs = [_run_of(t) for t in whole.trials]
    assert max(r[0] for r in runs[1:]) >= 1  # it did restart, with twice the population
    first = next(i for i, r in enumerate(runs) if r and r[0] == 1)
    assert [r for r in runs[first:] if r[0] == 1][: 2 * lam] == [(1, 0)] * min(
        2 * lam, len(runs) - first
    )
    assert [_run_of(t) for t in resumed.trials] == runs
    assert [t.params for t in resumed.trials] == [t.params for t in whole.trials]
    assert [t.value for t in resumed.trials] == [t.value for t in whole.trials]


def test_seeds_below_one_is_one_line_and_exit_2(tmp_path, capsys):
    from ioc_mujoco import cli

    argv = ["study", "--model", VERTICAL, "--budget", "tiny", "--seeds", "0"]
    assert cli.main(argv + ["--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "--seeds must be at least 1" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "s").exists()
