"""Real signals to real ``eic-drake`` processes: interrupts keep the work, workers die with the parent.

Each test starts the installed console script in a subprocess, waits until it is busy
(progress line or first record), sends SIGINT or SIGTERM, and checks the exit code, the
files on disk (complete and consistent: ``metrics.json`` / ``montecarlo.json`` checksums)
and, for ``montecarlo``, that no worker process is left (docs/errors.md#interrupts).
"""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eic_drake import cli
from eic_drake.io import verify_folder

SCRIPT = Path(sys.executable).with_name("eic-drake")


def _wait_for(predicate, timeout, proc):
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _children(pid: int) -> list:
    """Pids whose parent is ``pid`` (from /proc)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                kids.append(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_during_run_keeps_log_and_metrics_and_replaces_the_earlier_run(tmp_path, sig):
    out = tmp_path / "run"
    out.mkdir()
    # An earlier run's files (its manifest lists old.png) and a file of the user's.
    (out / "old.png").write_bytes(b"old plot")
    (out / "log.npz").write_bytes(b"an older, truncated log")
    (out / "metrics.json").write_text(json.dumps({"status": "ok", "files": {"old.png": {}, "log.npz": {}}}))
    (out / "notes.txt").write_text("mine")
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([str(SCRIPT), "run", "furuta-eic", "--duration", "20", "--no-plots",
                                 "--out", str(out)], stdout=subprocess.PIPE, stderr=err, text=True)
        started = _wait_for(lambda: "t =   1.0" in err_path.read_text(), 120, proc)
        assert started, err_path.read_text()
        assert not (out / "old.png").exists() and not (out / "metrics.json").exists()  # removed at the start
        proc.send_signal(sig)
        stdout, _ = proc.communicate(timeout=60)
    stderr = err_path.read_text()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr.splitlines()[-1]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "status interrupted" in stdout
    # Progress marks come once per simulated second: the run stopped after the last mark it
    # printed and before the next one.
    marks = [float(m) for m in re.findall(r"t =\s+([0-9.]+) / 20 s", stderr)]
    assert marks and marks[-1] <= metrics["final_time"] < marks[-1] + 1.0 < 20.0
    log = np.load(out / "log.npz")
    assert log["t"][-1] == pytest.approx(metrics["final_time"], abs=2.5e-3)  # the log reaches the stop
    assert verify_folder(out) == []
    with np.load(out / "log.npz") as log:
        assert log["t"][-1] == pytest.approx(metrics["final_time"], abs=1e-9)
        assert len(log["t"]) == metrics["samples"] and np.all(np.isfinite(log["q"]))
    assert sorted(p.name for p in out.iterdir()) == ["log.npz", "metrics.json", "notes.txt"]


@pytest.mark.slow
def test_sigterm_to_montecarlo_stops_its_workers_keeps_records_and_resumes(tmp_path, capsys):
    out = tmp_path / "mc"
    argv = ["montecarlo", "furuta-eic", "--runs", "5", "--workers", "2", "--duration", "6", "--out", str(out)]
    proc = subprocess.Popen([str(SCRIPT), *argv, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    records = out / "records.jsonl"
    assert _wait_for(lambda: records.is_file() and records.read_text().count("\n") >= 1, 180, proc), \
        proc.communicate(timeout=10)[1]
    workers = _children(proc.pid)
    assert len(workers) >= 2  # two pool workers (and the resource tracker)
    written = records.read_text().count("\n")
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "--resume continues" in stderr
    end = time.time() + 15
    while time.time() < end and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert [p for p in workers if _alive(p)] == [], "worker processes outlived the parent"
    study = json.loads((out / "montecarlo.json").read_text())
    assert study["options"]["status"] == "interrupted"
    kept = [json.loads(line) for line in records.read_text().splitlines()]
    # every record written before the signal is kept, the two runs in flight at most added,
    # and the study stopped short of its 5 runs
    assert written <= len(kept) <= written + 2 and len(kept) < 5 and len(study["records"]) == len(kept)
    assert verify_folder(out, "montecarlo.json") == []

    # Without --resume the unfinished study is not silently thrown away.
    code = cli.main(argv + ["--quiet"])
    assert code == 2 and "holds an unfinished study" in capsys.readouterr().err
    # A different setting cannot resume it.
    code = cli.main(argv[:-2] + ["--seed", "7", "--out", str(out), "--resume", "--quiet"])
    assert code == 2 and "other settings (base_seed)" in capsys.readouterr().err
    code = cli.main(argv + ["--resume", "--quiet", "--workers", "1"])
    assert code == 0, capsys.readouterr().err
    final = json.loads((out / "montecarlo.json").read_text())
    assert final["options"]["status"] == "complete" and final["options"]["resumed"] == len(kept)
    assert [r["index"] for r in final["records"]] == list(range(5))
    assert [r["seed"] for r in final["records"]] == list(range(5))
    lines = records.read_text().splitlines()
    assert len(lines) == 5 and sorted(json.loads(x)["index"] for x in lines) == list(range(5))
    assert verify_folder(out, "montecarlo.json") == []


@pytest.mark.slow
def test_dask_scheduler_going_away_mid_study_keeps_the_records(tmp_path):
    """A real scheduler and worker on 127.0.0.1; the scheduler is killed after the first record."""
    pytest.importorskip("distributed")
    import socket

    dask = Path(sys.executable).with_name("dask")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = tmp_path / "mc"
    try:
        time.sleep(3)
        proc = subprocess.Popen([str(SCRIPT), "montecarlo", "furuta-eic", "--runs", "6", "--duration", "4",
                                 "--executor", "dask", "--scheduler", address, "--timeout", "3", "--out", str(out),
                                 "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert _wait_for(lambda: (out / "records.jsonl").is_file(), 120, proc), proc.communicate(timeout=10)[1]
        written = (out / "records.jsonl").read_text().count("\n")
        sched.kill()
        t0 = time.time()
        _, stderr = proc.communicate(timeout=60)
        assert time.time() - t0 < 30
    finally:
        for p in (sched, worker):
            p.terminate()
            p.wait(timeout=30)
    assert proc.returncode == 2
    assert stderr.strip().splitlines()[-1].startswith("eic-drake: error: ")
    assert "records.jsonl (--resume continues)" in stderr
    kept = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    # what was written before the scheduler went away is kept (one worker: at most its run in
    # flight added), and the study did not complete
    assert written <= len(kept) <= written + 1 and len(kept) < 6 and all(r["status"] != "failed" for r in kept)


def test_sigint_during_faults_stops_the_catalogue_at_the_interrupted_run(tmp_path):
    """The interrupted fault keeps its log; the catalogue does not go on to the next faults.

    Independent of the machine's speed: each 30 s run takes over a second of wall time, and the
    folders are checked against the runs the process reported as finished before the signal.
    """
    out = tmp_path / "faults"
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([str(SCRIPT), "faults", "furuta-eic", "--duration", "30", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=err, text=True)
        assert _wait_for(lambda: "baseline: ok" in err_path.read_text(), 240, proc), err_path.read_text()
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        t0 = time.time()
        proc.communicate(timeout=60)
    stderr = err_path.read_text()
    assert proc.returncode == 130 and time.time() - t0 < 10, stderr
    finished = [line.split(":")[0].strip() for line in stderr.splitlines()
                if line.startswith("  ") and ": " in line and "interrupted" not in line]
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    # every finished run and at most one more (the interrupted one, absent if the signal came
    # before its simulation started: no log to keep); never the whole catalogue of 11
    assert "baseline" in finished and set(finished) <= set(folders), (finished, folders)
    assert len(folders) - len(finished) <= 1 and len(folders) < 11, (finished, folders)
    statuses = {name: json.loads((out / name / "metrics.json").read_text())["status"] for name in folders}
    extra = set(folders) - set(finished)
    assert all(statuses[name] == "interrupted" for name in extra), statuses
    assert "interrupted" in stderr or extra, stderr
    assert all(verify_folder(out / name) == [] for name in folders)
