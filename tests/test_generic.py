"""Any robot: description files, the upright from the model, generic experiments, balance status."""

import shutil

import numpy as np
import pytest

from eic_drake.errors import PartitionError, RobotDescriptionError
from eic_drake.experiment import make_scenario, run_experiment
from eic_drake.metrics import balance_verdict
from eic_drake.operating_point import default_push_point, find_upright, is_hanging, unstable_rate
from eic_drake.robot_description import GENERIC_FRICTION, robot_description
from eic_drake.robots import make_plant, partition_of, resolve_robot

ACROBOT = "package://drake/examples/acrobot/Acrobot.urdf"
CART_POLE = "package://drake/examples/multibody/cart_pole/cart_pole.sdf"


def test_shipped_descriptions_hold_the_robot_facts():
    furuta = robot_description("furuta")
    assert furuta.input.kind == "motor" and furuta.input.limit == 10.0
    assert furuta.push.body == "pendulum" and furuta.nominal_models[:2] == ["n1", "n2"]
    assert robot_description("leg3").absolute_chains == {"theta3": "theta2"}
    assert robot_description("triple_cart").absolute_chains == {"theta2": "theta1", "theta3": "theta2"}
    assert robot_description(ACROBOT).is_generic  # Drake's files have no description beside them


def test_user_copy_is_found_by_its_own_description_not_its_stem(tmp_path):
    from eic_drake.diagrams.generic import resolved_scenario
    from eic_drake.gap import gap_preset

    _, original = resolve_robot("furuta")
    bare = tmp_path / "bare" / "furuta.urdf"  # same stem as the shipped robot, no description
    bare.parent.mkdir()
    shutil.copy(original, bare)
    described = tmp_path / "mine" / "mybot.urdf"  # another name, with the description copied
    described.parent.mkdir()
    shutil.copy(original, described)
    shutil.copy(original.with_suffix(".yaml"), described.with_suffix(".yaml"))

    generic = robot_description(str(bare))
    assert generic.is_generic and generic.push is None and generic.gains is None
    hw = gap_preset("hardware", str(bare))
    assert (hw.coulomb_actuated, hw.coulomb_unactuated) == GENERIC_FRICTION[:2]
    s, _ = resolved_scenario(make_scenario("eic", {"robot": str(bare)}))
    assert s.motor is False and s.gains_auto is True
    # ... unless the scenario names a description file.
    s, _ = resolved_scenario(make_scenario("eic", {"robot": str(bare), "description": str(original.with_suffix(".yaml"))}))
    assert s.motor is True and s.input_limit == 10.0

    mine = robot_description(str(described))
    assert mine.push == robot_description("furuta").push
    s, _ = resolved_scenario(make_scenario("eic", {"robot": str(described)}))
    assert s.motor is True and s.gains_auto is False and (s.gains.kp1, s.gains.kp2) == (10.0, 1000.0)
    # The copy with its description runs exactly like the shipped robot.
    a = run_experiment("furuta-eic", {"robot": str(described)}, duration=1.0).arrays
    b = run_experiment("furuta-eic", duration=1.0).arrays
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["u"], b["u"])


def test_upright_of_drake_robots_is_at_pi_and_zero_hangs():
    for robot, joint in ((ACROBOT, "shoulder"), (CART_POLE, "PolePin")):
        plant = make_plant(robot)
        part = partition_of(plant)
        q_up = find_upright(plant, part)
        k = part.joint_names.index(joint)
        assert q_up[k] == pytest.approx(np.pi, abs=1e-9)
        assert is_hanging(plant, part, np.zeros(len(q_up)))
        assert not is_hanging(plant, part, q_up)
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, q_up)
        v_up = plant.CalcPotentialEnergy(ctx)
        for dq in (-0.05, 0.05):
            q = q_up.copy()
            q[k] += dq
            plant.SetPositions(ctx, q)
            assert plant.CalcPotentialEnergy(ctx) < v_up
    # Cart-pole with the cart locked: a point mass on a 0.5 m rod falls at sqrt(g / l).
    plant = make_plant(CART_POLE)
    part = partition_of(plant)
    assert unstable_rate(plant, part, find_upright(plant, part)) == pytest.approx(np.sqrt(9.81 / 0.5), rel=1e-6)


def test_default_push_point_is_the_far_end_of_the_last_link():
    plant = make_plant(ACROBOT)
    part = partition_of(plant)
    body, point = default_push_point(plant, part, find_upright(plant, part))
    # Lower link: centre of mass 1 m from the elbow, inertia 0.33 about the axis -> a 2 m rod.
    assert body == "lower_link" and point[2] == pytest.approx(-2.0, abs=0.01)
    plant = make_plant(CART_POLE)
    part = partition_of(plant)
    body, point = default_push_point(plant, part, find_upright(plant, part))
    assert body == "Pole" and np.allclose(point, 0.0, atol=1e-6)  # the point mass itself


def test_family_conditions_and_weld_messages():
    from eic_drake.experiment import get_experiment

    with pytest.raises(PartitionError, match="use eic"):
        get_experiment("ceic").build(make_scenario("ceic", {"robot": ACROBOT}))
    with pytest.raises(PartitionError, match="use the ceic experiment"):
        get_experiment("eic").build(make_scenario("eic", {"robot": "triple_cart"}))
    floating = "package://drake/examples/acrobot/Acrobot_no_collision.urdf"
    with pytest.raises(RobotDescriptionError, match="--set weld=base_link"):
        make_plant(floating)
    assert partition_of(make_plant(floating, weld="base_link")).unactuated_names == ("shoulder",)


def test_balance_verdict_decides_by_the_upright_and_the_tracking_error():
    t = np.linspace(0, 1, 11)
    up = [0.0, np.pi]
    q_ref = np.zeros((11, 1))
    good = np.column_stack([0.01 * t, np.pi + 0.01 * t])
    assert balance_verdict("ok", "", good, q_ref, up, 1.0, [1.0])["status"] == "ok"
    leaning = np.column_stack([0.01 * t, np.pi + 1.6 * t])  # pole 1.6 rad off the upright
    v = balance_verdict("ok", "", leaning, q_ref, up, 1.2, [1.0])
    assert v["status"] == "unbalanced" and "unactuated" in v["status_criterion"]
    runaway = np.column_stack([146.0 * t, np.pi + 0.01 * t])  # cart 146 m off its reference
    v = balance_verdict("ok", "", runaway, q_ref, up, 1.2, [1.0])
    assert v["status"] == "unbalanced" and "actuated error" in v["status_criterion"]
    assert balance_verdict("diverged", "balance lost", good, q_ref, up, 1.2, [1.0])["status"] == "diverged"


def test_analyze_at_the_true_upright_matches_the_simulated_growth():
    """An unstable loop on the unmodified cart-pole: analyze's growth rate vs a nonlinear simulation."""
    from eic_drake.analysis.linearize import analyze_experiment

    over = {"gap": "none", "gains": {"kp1": 1.0, "kd1": 1.5, "kp2": 30.0, "kd2": 2.0}}
    report = analyze_experiment("eic", over)
    sigma = report["max_real_part"]
    assert report["spectral_radius"] > 1 and 0.5 < sigma < 2.0
    result = run_experiment("eic", dict(over, reference={}, initial_state={"PolePin": np.pi + 1e-6},
                                        unactuated_bound=3.0, tracking_bound=100.0), duration=12.0)
    t, dev = result.arrays["t"], np.abs(result.arrays["q"][:, 1] - np.pi)
    peaks = [i for i in range(1, len(t) - 1) if dev[i] >= dev[i - 1] and dev[i] > dev[i + 1] and t[i] > 4.0]
    slope = np.polyfit(t[peaks], np.log(dev[peaks]), 1)[0]
    assert slope == pytest.approx(sigma, rel=0.1)


@pytest.mark.slow
def test_drake_cart_pole_and_acrobot_balance_with_auto_gains():
    """The README's two commands, shortened (the 20 s runs are in the slow tests)."""
    for robot in (CART_POLE, ACROBOT):
        result = run_experiment("eic", {"robot": robot}, duration=4.0)
        assert result.metrics["status"] == "ok", result.metrics["status_criterion"]
        assert result.metrics["auto_gains"]["spectral_radius"] < 1.0
        assert result.metrics["balance"]["max_unactuated_deviation"][0] < 0.2


@pytest.mark.slow
def test_cart_pole_20s_sinusoid_results():
    result = run_experiment("eic", {"reference": {"CartSlider": [[0.1, 0.5]]}}, duration=20.0)
    m = result.metrics
    assert m["status"] == "ok"
    assert m["errors"]["PolePin"]["mean"] < 0.02
    assert m["errors"]["CartSlider"]["mean"] < 0.3 * 0.1


@pytest.mark.slow
def test_acrobot_20s_small_elbow_reference_balances():
    result = run_experiment("eic", {"robot": ACROBOT}, duration=20.0)
    assert result.metrics["status"] == "ok", result.metrics["status_criterion"]
    assert result.metrics["errors"]["shoulder"]["mean"] < 0.1


FIXED = {"gains": {"kp1": 1.0, "kd1": 1.5, "kp2": 100.0, "kd2": 20.0}}


def test_units_in_logs_and_tidy_csv_export(tmp_path):
    import csv

    from eic_drake.commands.export import export_csv
    from eic_drake.experiment import save_result

    result = run_experiment("eic", FIXED, duration=0.5)
    save_result(result, tmp_path, plots=False)
    with np.load(tmp_path / "log.npz") as d:
        assert list(d["joint_units"]) == ["m", "rad"] and list(d["coordinate_units"]) == ["m", "rad"]
        q = d["q"]
    assert result.metrics["units"]["u"] == "N" and result.metrics["units"]["q"] == ["m", "rad"]
    rows = list(csv.DictReader(open(export_csv(tmp_path))))
    pole = [r for r in rows if r["signal"] == "q" and r["joint"] == "PolePin"]
    assert len(pole) == len(q) and {r["unit"] for r in pole} == {"rad"}
    assert float(pole[-1]["value"]) == pytest.approx(q[-1, 1], rel=1e-8)
    assert {r["unit"] for r in rows if r["signal"] == "u"} == {"N"}
    assert {r["unit"] for r in rows if r["signal"] == "v" and r["joint"] == "CartSlider"} == {"m/s"}


def test_reused_out_folder_keeps_only_this_runs_outputs(tmp_path):
    from eic_drake.cli import main

    args = ["run", "eic", "--duration", "0.2", "--quiet", "--out", str(tmp_path),
            "--set", "gains={kp1: 1, kd1: 1.5, kp2: 100, kd2: 20}"]
    (tmp_path / "notes.txt").write_text("mine")
    assert main(args) == 0 and (tmp_path / "bem.png").is_file()
    assert main(args + ["--no-plots"]) == 0
    assert not list(tmp_path.glob("*.png"))  # the previous run's plots are gone
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "log.npz").is_file()


def test_animation_is_self_contained_html_and_the_server_is_closed(tmp_path):
    import re
    import socket

    from eic_drake.animation import write_animation

    result = run_experiment("eic", dict(FIXED, robot=ACROBOT, gains={"kp1": 0.23, "kd1": 2.06, "kp2": 236.0,
                                                                       "kd2": 100.0}), duration=0.3)
    anim = write_animation(result, tmp_path / "animation.html")
    html = anim.path.read_text()
    assert anim.frames == 10 and len(html) > 100_000
    assert not re.search(r"<script[^>]+src=[\"']https?://", html)  # nothing fetched from the network
    import base64

    payload = b"".join(base64.b64decode(m) for m in re.findall(r"data:application/octet-binary;base64,([^\"]+)", html))
    assert b"lower_link" in payload and b"set_animation" in payload  # the URDF's visuals, animated
    with socket.socket() as s:
        s.settimeout(1.0)
        assert s.connect_ex(("127.0.0.1", anim.port)) != 0  # no server left running


def test_motor_refused_on_a_prismatic_cart():
    from eic_drake.errors import ConfigurationError
    from eic_drake.experiment import get_experiment

    scenario = make_scenario("furuta-eic", {"robot": CART_POLE, "initial_state": {}})
    with pytest.raises(ConfigurationError, match="CartSlider is prismatic: set motor=false"):
        get_experiment("furuta-eic").build(scenario)


def test_tune_uses_bounds_scaled_by_the_robots_falling_rate():
    from eic_drake.analysis.tune import tune
    from eic_drake.auto_gains import scaled_bounds

    result = tune("eic", overrides=FIXED, maxiter=1, popsize=1)
    lam = np.sqrt(9.81 / 0.5)
    assert np.allclose(result.bounds, scaled_bounds(lam), rtol=1e-6)
    for value, (lo, hi) in zip(result.values.values(), result.bounds):
        assert lo <= value <= hi
    assert result.spectral_radius < 1.0


def test_peic_default_uses_the_legs_description_recipe():
    result = run_experiment("peic", duration=2.0)
    assert list(result.arrays["coordinate_names"]) == ["theta1", "theta2", "theta3_abs"]
    assert result.scenario.coordinates == "auto" and result.setup.resolved_scenario.bem_velocity == "reference"
    assert result.metrics["status"] == "ok", result.metrics["status_criterion"]


def test_describe_reports_the_upright_and_the_hanging_pose(capsys):
    from eic_drake.cli import main
    from eic_drake.commands.core import describe

    report = describe(ACROBOT)
    assert report["upright"] == pytest.approx([np.pi, 0.0]) and report["zero_is_hanging"] is True
    assert describe("furuta")["zero_is_hanging"] is False
    assert main(["describe", CART_POLE]) == 0
    assert "q = 0 is a hanging equilibrium" in capsys.readouterr().out
