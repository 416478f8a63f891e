"""Monte Carlo on parallel workers, process pool and Dask (issue 6 part 3)."""

import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from eic_drake.analysis.montecarlo import default_variation, run_monte_carlo, wilson_interval
from eic_drake.cli import main

# Short runs: 2 s of furuta-eic, "after convergence" from 1 s.
STUDY = dict(duration=2.0, overrides={"steady_window": 1.0}, base_seed=10, progress=False)
RUNS = 4


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as ex:
        yield ex


@pytest.fixture(scope="module")
def two_workers(pool):
    return run_monte_carlo("furuta-eic", RUNS, executor=pool, **STUDY)


def test_wilson_interval_matches_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == (pytest.approx(0.4902, abs=1e-4), pytest.approx(0.9433, abs=1e-4))
    assert all(np.isnan(wilson_interval(0, 0)))


@pytest.mark.slow
def test_runs_are_seeded_variations_in_the_box(two_workers):
    recs = two_workers.records
    assert [r["index"] for r in recs] == list(range(RUNS))
    assert [r["seed"] for r in recs] == [10 + i for i in range(RUNS)]
    states = np.array([[r["variation"]["initial_state"][j] for j in ("theta1", "theta2")] for r in recs])
    assert np.all(np.abs(states) <= 0.05) and len({tuple(s) for s in states}) == RUNS
    s = two_workers.summary
    assert s["completed"] == RUNS and s["failed"] == 0
    assert s["balanced_fraction"] == 1.0 and s["balanced_interval"][0] > 0.4
    assert 0 <= s["eta"] <= 1 and s["eta_interval"][0] <= s["eta"] <= s["eta_interval"][1]
    assert set(s["mean_abs_error"]) == {"theta1", "theta2"}
    assert s["mean_abs_error"]["theta2"]["count"] == RUNS
    # runs really differ (noise seed, gap draw, initial state)
    e1 = [r["errors"]["theta1"] for r in recs]
    assert len(set(e1)) == RUNS


@pytest.mark.slow
def test_same_seeds_identical_with_one_and_two_workers(two_workers):
    one = run_monte_carlo("furuta-eic", RUNS, workers=1, **STUDY)
    assert one.options["executor"] == "ProcessPoolExecutor" and one.options["workers"] == 1
    assert one.comparable() == two_workers.comparable()
    assert one.summary == two_workers.summary
    # The runs happened in the pools' worker processes, not in this one: one process for
    # the one-worker pool, at most two for the two-worker pool.
    one_pids = {r["worker_pid"] for r in one.records}
    two_pids = {r["worker_pid"] for r in two_workers.records}
    assert len(one_pids) == 1 and 1 <= len(two_pids) <= 2
    assert os.getpid() not in one_pids | two_pids


@pytest.mark.slow
def test_dask_distributed_executor_gives_the_same_results(two_workers):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        result = run_monte_carlo("furuta-eic", RUNS, executor=client.get_executor(), **STUDY)
    assert result.options["executor"] == "ClientExecutor"
    assert result.comparable() == two_workers.comparable()


def _one_bad_run(scenario, index, seed, rng, box, joints):
    over = default_variation(scenario, index, seed, rng, box, joints)
    if index == 1:
        over["gains"] = {"kp1": -1.0}  # rejected when the worker builds the scenario
    return over


@pytest.mark.slow
def test_a_raising_run_is_recorded_with_seed_and_error(pool):
    result = run_monte_carlo("furuta-eic", 3, executor=pool, variation=_one_bad_run, **STUDY)
    bad = result.records[1]
    assert bad["status"] == "failed" and bad["seed"] == 11
    assert "ConfigurationError" in bad["error"] and "kp1" in bad["error"]
    s = result.summary
    assert s["failed"] == 1 and s["completed"] == 2
    assert s["failures"] == [{"index": 1, "seed": 11, "error": bad["error"]}]
    assert [r["status"] for r in result.records].count("ok") == 2


@pytest.mark.slow
def test_montecarlo_command_writes_summary_and_plot(tmp_path, capsys):
    code = main(["montecarlo", "furuta-eic", "--runs", "2", "--workers", "1", "--duration", "1",
                 "--set", "steady_window=0.5", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    assert "balanced fraction" in out and "η" in out
    data = json.loads((tmp_path / "montecarlo.json").read_text())
    assert data["summary"]["runs"] == 2 and len(data["records"]) == 2
    assert (tmp_path / "montecarlo.png").stat().st_size > 0
    assert main(["montecarlo", "furuta-eic", "--runs", "0"]) == 2
