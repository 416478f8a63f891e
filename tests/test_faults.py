"""Faults: each catalogue entry changes what it names, and every run keeps a complete log.

Short runs (4 s for the Furuta, 3 s for the leg, impacts at half the duration) in the
default suite; the papers' 30 s catalogue is marked slow. The log of every run must reach
the end its status claims: the duration for "ok", ``diverged_at`` for "diverged".
"""

import dataclasses
import json

import numpy as np
import pytest

from eic_drake import cli
from eic_drake.errors import ConfigurationError
from eic_drake.analysis.faults import (base_scenario, catalogue, impact_threshold, impact_time, log_is_complete,
                              run_faults, select_faults)


def _by_name(faults):
    return {f.name: f for f in faults}


def _changed_gap_fields(a, b):
    ga, gb = a.reality_gap(), b.reality_gap()
    return {f.name for f in dataclasses.fields(ga) if getattr(ga, f.name) != getattr(gb, f.name)}


def test_each_fault_changes_what_it_names_and_nothing_else():
    base = base_scenario("furuta-eic")
    gap = base.reality_gap()
    faults = _by_name(catalogue())
    expected_gap = {
        "noise-x3": ({"noise_std"}, lambda g: g.noise_std == pytest.approx(3 * gap.noise_std)),
        "encoder-div4": ({"encoder_counts"}, lambda g: g.encoder_counts == gap.encoder_counts // 4 == 1024),
        "params-20pct": ({"parameter_error"}, lambda g: g.parameter_error == 0.2),
        "delay+1": ({"delay_steps"}, lambda g: g.delay_steps == gap.delay_steps + 1),
        "coulomb-x2": ({"coulomb_actuated", "coulomb_unactuated"},
                       lambda g: g.coulomb_actuated == 2 * gap.coulomb_actuated > 0
                       and g.coulomb_unactuated == 2 * gap.coulomb_unactuated > 0),
    }
    for name, (fields, check) in expected_gap.items():
        s = faults[name].apply(base)
        assert _changed_gap_fields(s, base) == fields, name
        assert check(s.reality_gap()), name
        assert s.disturbance is None and s.input_limit == base.input_limit, name
    assert faults["baseline"].apply(base).disturbance is None
    for impulse in (0.05, 0.10, 0.15, 0.20):
        s = faults[f"impact-{impulse:.2f}"].apply(base)
        assert (s.disturbance.time, s.disturbance.impulse) == (17.0, impulse)
        assert not _changed_gap_fields(s, base)
    s = faults["saturation-half"].apply(base)
    assert s.input_limit == 5.0 and s.disturbance.impulse == 0.05  # ±5 V with the paper's impact
    assert not _changed_gap_fields(s, base)


def test_faults_build_on_user_overrides_and_unknown_names_are_refused():
    base = base_scenario("furuta-eic", {"gap": "hardware", "gap_options": {"noise_std": 0.002}})
    s = _by_name(catalogue())["noise-x3"].apply(base)
    assert s.reality_gap().noise_std == pytest.approx(0.006)
    assert s.reality_gap().delay_steps == 1  # the hardware preset is kept
    assert _by_name(catalogue())["delay+1"].apply(base).reality_gap().delay_steps == 2
    with pytest.raises(ConfigurationError, match="unknown fault 'meteor'"):
        select_faults(["baseline", "meteor"])


def test_impact_time():
    assert impact_time(base_scenario("furuta-eic")) == 17.0
    assert impact_time(base_scenario("leg3-peic")) == 17.0  # no disturbance of its own: the papers' 17 s
    assert impact_time(base_scenario("furuta-eic", duration=4.0)) == 2.0


def test_log_check_catches_a_truncated_log():
    t = np.arange(0, 401) / 100
    arrays = {"t": t, "q": np.zeros((t.size, 2)), "u": np.zeros((t.size, 1))}
    assert log_is_complete(arrays, {"status": "ok", "diverged_at": None}, 4.0, 0.01)
    assert not log_is_complete({**arrays, "t": t[:-5]}, {"status": "ok", "diverged_at": None}, 4.0, 0.01)
    assert not log_is_complete(arrays, {"status": "diverged", "diverged_at": 3.5}, 4.0, 0.01)
    gap = np.delete(t, 200)
    assert not log_is_complete({"t": gap}, {"status": "ok", "diverged_at": None}, 4.0, 0.01)
    assert not log_is_complete({**arrays, "u": np.zeros((t.size - 1, 1))},
                               {"status": "ok", "diverged_at": None}, 4.0, 0.01)


def _assert_saved_logs_complete(out, outcomes, period):
    """The saved log of every fault ends where its status says (checked here, not by the library)."""
    for o in outcomes:
        log = np.load(out / o.fault / "log.npz")
        metrics = json.loads((out / o.fault / "metrics.json").read_text())
        assert metrics["status"] == o.status
        t = log["t"]
        end = o.duration if o.status == "ok" else metrics["diverged_at"]
        assert t[-1] == pytest.approx(end, abs=1e-9), o.fault
        assert t[0] == 0.0 and np.diff(t).max() <= period * (1 + 1e-9), o.fault
        assert log["q"].shape[0] == log["u"].shape[0] == log["diagnostics"].shape[0] == t.size
        assert o.log_complete, o.fault


@pytest.fixture(scope="module")
def furuta_short(tmp_path_factory):
    out = tmp_path_factory.mktemp("furuta_faults")
    outcomes = run_faults("furuta-eic", duration=4.0, out_dir=out)
    return out, {o.fault: o for o in outcomes}


@pytest.mark.slow
def test_furuta_short_catalogue_statuses(furuta_short):
    out, rows = furuta_short
    assert list(rows) == [f.name for f in catalogue()]
    quiet = ["baseline", "noise-x3", "encoder-div4", "params-20pct", "delay+1", "coulomb-x2"]
    for name in quiet + ["impact-0.05", "impact-0.10", "saturation-half"]:
        assert rows[name].status == "ok", (name, rows[name].reason)
    # the paper's push: a pendulum excursion of about 0.3 rad, recovered
    assert 0.2 < rows["impact-0.05"].peak_unactuated < 0.45
    assert rows["impact-0.05"].settle_s is not None and rows["impact-0.05"].settle_s < 1.5
    # 4 N for 50 ms drops the pendulum shortly after the push at 2 s
    big = rows["impact-0.20"]
    assert big.status == "diverged" and 2.0 < big.diverged_at < 3.0 and "balance lost" in big.reason
    assert rows["baseline"].peak_unactuated < 0.1


@pytest.mark.slow
def test_furuta_short_catalogue_faults_have_their_effect(furuta_short):
    _, rows = furuta_short
    base = rows["baseline"]
    # more noise and coarser encoders: a noisier pendulum; more friction: worse arm tracking
    assert rows["noise-x3"].errors["theta2"] > 1.3 * base.errors["theta2"]
    assert rows["encoder-div4"].errors["theta2"] > 1.3 * base.errors["theta2"]
    assert rows["coulomb-x2"].errors["theta1"] > 1.2 * base.errors["theta1"]
    # ±5 V binds during the push (unsaturated, the push needs more than 5 V)
    assert rows["impact-0.05"].max_abs_u > 5.5
    assert rows["saturation-half"].max_abs_u <= 5.0 + 1e-9 and rows["saturation-half"].saturated_fraction > 0
    assert base.bem_failures == 0


@pytest.mark.slow
def test_furuta_short_catalogue_logs_are_complete(furuta_short):
    out, rows = furuta_short
    _assert_saved_logs_complete(out, rows.values(), 1 / 400)
    report = json.loads((out / "faults.json").read_text())
    assert [r["fault"] for r in report["faults"]] == list(rows)
    md = (out / "faults.md").read_text()
    assert "| impact-0.20 |" in md and "diverged" in md and "eic-drake faults furuta-eic" in md


@pytest.mark.slow
def test_leg3_peic_short_catalogue(tmp_path):
    names = ["baseline", "impact-0.05", "impact-0.20", "delay+1", "params-20pct", "coulomb-x2"]
    outcomes = run_faults("leg3-peic", select_faults(names), duration=3.0, out_dir=tmp_path)
    rows = {o.fault: o for o in outcomes}
    for name in ("baseline", "impact-0.05", "delay+1", "params-20pct", "coulomb-x2"):
        assert rows[name].status == "ok", (name, rows[name].reason)
    assert rows["impact-0.20"].status == "diverged" and rows["impact-0.20"].diverged_at > 1.5
    assert rows["impact-0.05"].peak_unactuated > rows["baseline"].peak_unactuated + 0.1
    _assert_saved_logs_complete(tmp_path, outcomes, 1 / 200)


@pytest.mark.slow
def test_impact_threshold_brackets_the_failure():
    """Furuta EIC: 0.10 N s recovers, 0.15 N s does not (with 50 ms pulses: 2 N recovers, 3 N drops)."""
    result = impact_threshold("furuta-eic", duration=4.0, resolution=0.02)
    assert result.recovered is not None and result.failed is not None
    assert 0.10 <= result.recovered < result.failed <= 0.15
    assert result.failed - result.recovered <= 0.02
    assert [r[1] for r in result.runs[:3]] == ["ok", "ok", "diverged"]  # 0.05, 0.1, 0.2


def test_no_impact_threshold_when_the_robot_falls_without_a_push():
    """leg3 under plain EIC drifts in ker D_ua and falls by itself (Lemma 1): no threshold to report."""
    result = impact_threshold("leg3-eic", duration=4.0)
    assert result.recovered is None and result.failed is None and result.runs == []
    assert "falls without a push" in result.note and "none (" in result.summary()


@pytest.mark.slow
def test_faults_command(tmp_path, capsys):
    out = tmp_path / "report"
    code = cli.main(["faults", "furuta-eic", "--duration", "3", "--only", "baseline,impact-0.20",
                     "--out", str(out), "--quiet"])
    stdout, _ = capsys.readouterr()
    assert code == 0
    lines = [ln for ln in stdout.splitlines() if ln.startswith(("baseline", "impact-0.20"))]
    assert len(lines) == 2 and " ok " in lines[0] and "diverged" in lines[1]
    data = json.loads((out / "faults.json").read_text())
    assert [r["status"] for r in data["faults"]] == ["ok", "diverged"]
    assert (out / "impact-0.20" / "log.npz").is_file()
    md = (out / "faults.md").read_text()
    assert "`eic-drake faults furuta-eic --duration 3 --seed 0 --only baseline,impact-0.20`" in md
    assert data["command"] in md and "mean \\|e\\| theta2" in md  # pipes escaped inside table cells


@pytest.mark.parametrize("argv,message", [
    (["--only", "meteor"], "unknown fault 'meteor'"),
    (["--impulses", "0.1,-2"], "--impulses needs positive numbers"),
    (["--impulses", "big"], "--impulses must be comma-separated numbers"),
    (["--set", "gains.kp1=0"], "gain 'kp1' must be positive"),
])
def test_faults_command_bad_options(tmp_path, capsys, argv, message):
    code = cli.main(["faults", "furuta-eic", "--out", str(tmp_path), "--quiet"] + argv)
    _, err = capsys.readouterr()
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "faults.json").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["furuta-eic", "leg3-peic"])
def test_papers_30s_catalogue(tmp_path, name):
    """The 30 s fault tables of the closing note: every log complete, the quiet faults balanced."""
    outcomes = run_faults(name, out_dir=tmp_path)
    rows = {o.fault: o for o in outcomes}
    _assert_saved_logs_complete(tmp_path, outcomes, 1 / base_scenario(name).rate)
    for fault in ("baseline", "noise-x3", "encoder-div4", "params-20pct", "delay+1", "coulomb-x2"):
        assert rows[fault].status == "ok", (fault, rows[fault].reason)
    assert rows["impact-0.20"].status == "diverged" and 17.0 < rows["impact-0.20"].diverged_at < 19.0
    if name == "furuta-eic":  # the paper's push at 17 s is recovered, also at ±5 V
        assert rows["impact-0.05"].status == rows["saturation-half"].status == "ok"


@pytest.mark.slow
def test_leg3_peic_threshold_below_the_papers_push():
    """At 17 s (reference phase) the leg under PEIC already falls at 0.05 N s: the search goes down."""
    result = impact_threshold("leg3-peic", duration=22.0, resolution=0.01)
    assert result.failed is not None and result.failed <= 0.05
    assert result.recovered is not None and result.recovered < result.failed
    assert result.runs[0][:2] == (0.05, "diverged")


#: The cart from a small lean (the paper's initial state is beyond every controller here).
SMALL_CART_START = {"initial_state": {"x": 0.1, "theta1": 0.02, "theta2": 0.0, "theta3": 0.0}}


@pytest.mark.slow
def test_ceic_short_catalogue(tmp_path):
    """Tuned CEIC on the triple cart: balanced under the quiet faults, falls after a 0.2 N s push."""
    names = ["baseline", "impact-0.05", "impact-0.20", "delay+1", "saturation-half"]
    outcomes = run_faults("cart3-ceic-tuned", select_faults(names), overrides=SMALL_CART_START, duration=4.0,
                          out_dir=tmp_path)
    rows = {o.fault: o for o in outcomes}
    for name in ("baseline", "impact-0.05", "delay+1", "saturation-half"):
        assert rows[name].status == "ok", (name, rows[name].reason)
    assert rows["impact-0.20"].status == "diverged" and 2.0 < rows["impact-0.20"].diverged_at < 3.0
    assert rows["impact-0.05"].peak_unactuated > 2 * rows["baseline"].peak_unactuated
    _assert_saved_logs_complete(tmp_path, outcomes, 1 / 500)


def test_published_ceic_keeps_complete_logs_when_it_falls(tmp_path):
    """The published cascade falls: each run stops with its time and a complete log."""
    outcomes = run_faults("cart3-ceic", select_faults(["baseline", "delay+1"]), duration=2.0, out_dir=tmp_path)
    for o in outcomes:
        assert o.status == "diverged" and 0 < o.diverged_at < 2.0
    _assert_saved_logs_complete(tmp_path, outcomes, 1 / 500)


@pytest.mark.slow
def test_gp_short_catalogue_keeps_complete_logs(tmp_path):
    """GP-corrected EIC (trains or loads the cached GP first): complete logs for each fault."""
    names = ["baseline", "impact-0.05", "noise-x3", "delay+1"]
    outcomes = run_faults("furuta-eic-gp", select_faults(names), duration=3.0, out_dir=tmp_path)
    _assert_saved_logs_complete(tmp_path, outcomes, 1 / 400)
    for o in outcomes:
        log = np.load(tmp_path / o.fault / "log.npz")
        assert log["gp_variance"].shape[0] == log["t"].size
