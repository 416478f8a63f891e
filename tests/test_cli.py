"""The command line: contract keys, files written, one-line errors with exit code 2."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from eic_drake.cli import main


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_describe_json_has_the_contract_keys(capsys):
    code, out, _ = run_cli(capsys, "describe", "furuta", "--json")
    assert code == 0
    data = json.loads(out)
    for key in ("joints", "actuated", "n", "m", "family", "q", "mass_matrix", "d_ua_singular_values", "gravity"):
        assert key in data
    assert data["joints"] == ["theta1", "theta2"] and data["actuated"] == [True, False]
    assert data["family"] == "EIC" and np.array(data["mass_matrix"]).shape == (2, 2)
    code, out, _ = run_cli(capsys, "describe", "furuta", "--json", "--q", "0,1.2")
    assert abs(json.loads(out)["gravity"][1] - 0.127 * 9.81 * 0.156 * np.sin(1.2)) < 1e-9



def test_describe_reports_the_nominals_conditions_and_rho(capsys):
    code, out, _ = run_cli(capsys, "describe", "furuta", "--json", "--nominal", "n2", "--nominal", "n2-literal")
    assert code == 0
    reports = json.loads(out)["nominal_reports"]
    assert set(reports) == {"n2", "n2-literal"}
    # The converted S^n2 meets the time-delay condition, the printed one does not (docs/gp.md#conventions).
    assert reports["n2"]["rho_max"] < 1 < reports["n2-literal"]["rho_max"]
    assert reports["n2"]["C1"] and reports["n2"]["C2"] and reports["n2"]["coupling_signs_match"]
    assert not reports["n2-literal"]["coupling_signs_match"]
    code, _, err = run_cli(capsys, "describe", "leg3", "--nominal", "n1")
    assert code == 2 and "not written for robot 'leg3'" in err

def test_run_writes_log_metrics_and_plots(tmp_path, capsys):
    out_dir = tmp_path / "run"
    code, out, _ = run_cli(capsys, "run", "furuta-eic", "--duration", "2", "--quiet", "--out", str(out_dir),
                           "--set", "gains.kp1=12", "--set", "disturbance=null")
    assert code == 0 and "status ok" in out
    log = np.load(out_dir / "log.npz")
    for key in ("t", "q", "v", "u", "q_ref", "q_bem", "joint_names", "actuated"):
        assert key in log.files
    T = len(log["t"])
    assert log["q"].shape == (T, 2) and log["u"].shape == (T, 1) and log["q_bem"].shape == (T, 1)
    assert np.allclose(np.diff(log["t"]), 1 / 400)
    metrics = json.loads((out_dir / "metrics.json").read_text())
    for key in ("status", "diverged_at", "errors", "steady_window", "effort", "wall_s", "realtime_factor"):
        assert key in metrics
    assert metrics["scenario"]["gains"]["kp1"] == 12.0
    for png in ("tracking.png", "bem.png", "input.png"):
        assert (out_dir / png).stat().st_size > 1000


@pytest.mark.parametrize("argv,message", [
    (["run", "no-such-experiment"], "unknown experiment 'no-such-experiment'"),
    (["show", "leg3-neic", "--set", "gains.kpx=1"], "unknown scenario key 'gains.kpx'"),
    (["show", "leg3-neic", "--set", "alpha=-1"], "alpha must be positive and finite, got -1"),
    (["show", "furuta-eic", "--set", "duration=abc"], "scenario key 'duration' needs a number, got 'abc'"),
    (["describe", "nowhere/robot.urdf"], "robot file not found"),
    (["show", "furuta-eic", "--set", "gap=lab"], "unknown reality-gap preset 'lab'"),
])
def test_user_errors_print_one_line_and_exit_2(capsys, argv, message):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_show_prints_the_whole_scenario_as_yaml(capsys):
    import yaml

    code, out, _ = run_cli(capsys, "show", "leg3-peic", "--set", "q_au=[theta1]")
    data = yaml.safe_load(out)
    for key in ("robot", "duration", "seed", "gap", "reference", "gains", "initial_state", "disturbance", "q_au"):
        assert key in data
    assert data["q_au"] == ["theta1"]


def test_analyze_shows_why_eic_drifts_and_b2_fails(capsys):
    """leg3 EIC: an eigenvalue on the unit circle (null-space drift); PEIC stable; B2 unstable."""
    reports = {}
    for name, extra in (("leg3-eic", []), ("leg3-peic", []), ("leg3-peic", ["--set", "robot=leg3_b2"])):
        code, out, _ = run_cli(capsys, "analyze", name, "--json", *extra)
        assert code == 0
        reports[(name, bool(extra))] = json.loads(out)
    assert abs(reports[("leg3-eic", False)]["spectral_radius"] - 1.0) < 1e-3
    assert reports[("leg3-peic", False)]["stable"]
    b2 = reports[("leg3-peic", True)]
    assert not b2["stable"] and b2["max_real_part"] > 2.0


def test_console_script_exit_code():
    exe = [sys.executable, "-m", "eic_drake.cli"]
    proc = subprocess.run(exe + ["run", "nope"], capture_output=True, text=True)
    assert proc.returncode == 2 and "unknown experiment" in proc.stderr


def test_wall_limit_option_stops_a_long_run_and_keeps_its_log(tmp_path, capsys):
    """``--wall-limit`` is the scenario's ``wall_limit``: a 1e5 s run stops after ~1 s of wall clock."""
    import json as _json

    out = tmp_path / "long"
    from eic_drake import cli

    code = cli.main(["run", "furuta-eic", "--duration", "1e5", "--wall-limit", "1", "--no-plots", "--quiet",
                     "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    metrics = _json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"]["wall_limit"] == 1.0
    assert metrics["status"] != "ok" and "wall" in metrics["reason"]
    assert 0 < metrics["final_time"] < 1e5 and metrics["wall_s"] < 5.0
    assert (out / "log.npz").is_file()


@pytest.mark.parametrize("preset, expected", [(None, "1"), ("3", "3")])
def test_command_line_pins_one_blas_thread_unless_the_user_set_one(preset, expected):
    """The command line sets OPENBLAS/OMP/MKL_NUM_THREADS before numpy loads (repeatable GP runs)."""
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                          "MKL_NUM_THREADS")}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    code = ("import sys, eic_drake.cli, os; "
            "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'], 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    value, omp, numpy_loaded = out.stdout.split()
    assert (value, omp) == (expected, "1")
    assert numpy_loaded == "False"  # so the setting reaches OpenBLAS when numpy loads
