"""Bad inputs: each one raises an error (or a CLI line + exit 2) that names it.

The catalogue of issue 8: robot descriptions, partition and options, nominal models,
run-time faults (non-finite input, ``D_ua`` rank loss, BEM failure), files and folders.
Run-time cases run short closed loops on Drake's Simulator.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eic_drake import cli
from eic_drake.closed_loop import build_closed_loop
from eic_drake.controllers.base import ControllerBase, DiagnosticsLayout
from eic_drake.controllers.eic import (EicChoice, EicFamilyController, EicGains, NeicChoice, PeicChoice,
                                       damped_right_inverse, make_eic_family_controller)
from eic_drake.dynamics import ActuatorMap, MultibodyDynamics, NominalDynamics
from eic_drake.eic_setup import build_eic_setup
from eic_drake.errors import ConfigurationError, ModelError, PartitionError, RobotDescriptionError
from eic_drake.experiment import make_scenario, run_experiment, run_setup, save_result
from eic_drake.analysis.faults import log_is_complete
from eic_drake.gap import gap_preset
from eic_drake.nominal import furuta_sn1_H, nominal_model
from eic_drake.robots import make_plant, partition_of
from eic_drake.simulation import simulate


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(capsys, argv, *fragments):
    code, _, err = run_cli(capsys, *argv)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("eic-drake: error: ")
    for fragment in fragments:
        assert fragment in err, err


# ----------------------------------------------------------------------------- URDF

_LINK = ('<link name="{name}"><inertial><mass value="0.5"/>'
         '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>{extra}</link>')
_JOINT = ('<joint name="{name}" type="{type}"><parent link="{parent}"/><child link="{child}"/>'
          '<origin xyz="{xyz}"/><axis xyz="{axis}"/></joint>')
_TRANSMISSION = ('<transmission type="SimpleTransmission" name="{j}_tr"><actuator name="{j}_motor"/>'
                 '<joint name="{j}"/><mechanicalReduction>1</mechanicalReduction></transmission>')


def two_link_urdf(path: Path, first="revolute", second="revolute", actuated=("j1",), fixed_base=True,
                  extra="") -> Path:
    """A two-link arm (j1 world→a about z, j2 a→b about x), written to ``path``."""
    text = '<?xml version="1.0"?><robot name="two_link">'
    text += '<link name="world"/>' if fixed_base else ""
    text += _LINK.format(name="a", extra=extra) + _LINK.format(name="b", extra="")
    if fixed_base:
        text += _JOINT.format(name="j1", type=first, parent="world", child="a", xyz="0 0 0", axis="0 0 1")
    text += _JOINT.format(name="j2", type=second, parent="a", child="b", xyz="0.1 0 0", axis="1 0 0")
    text += "".join(_TRANSMISSION.format(j=j) for j in actuated)
    text += "</robot>"
    path.write_text(text)
    return path


def test_well_formed_two_link_urdf_loads(tmp_path):
    """The helper's URDF is valid, so each broken variant below fails for its own reason."""
    part = partition_of(make_plant(two_link_urdf(tmp_path / "ok.urdf")))
    assert part.actuated_names == ("j1",) and part.unactuated_names == ("j2",)


def test_urdf_missing_file(tmp_path):
    with pytest.raises(RobotDescriptionError, match="robot file not found: .*missing.urdf"):
        make_plant(tmp_path / "missing.urdf")


def test_urdf_not_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(RobotDescriptionError, match="broken.urdf is not valid XML"):
        make_plant(path)


def test_urdf_unknown_package_uri(tmp_path):
    mesh = '<visual><geometry><mesh filename="package://no_such_package/arm.obj"/></geometry></visual>'
    path = two_link_urdf(tmp_path / "pkg.urdf", extra=mesh)
    with pytest.raises(RobotDescriptionError, match="unknown package 'no_such_package'"):
        make_plant(path)


def test_urdf_no_actuated_joint(tmp_path):
    with pytest.raises(PartitionError, match="no actuated joint"):
        make_plant(two_link_urdf(tmp_path / "none.urdf", actuated=()))


def test_urdf_every_joint_actuated(tmp_path):
    with pytest.raises(PartitionError, match="every joint is actuated, so there is no balance problem"):
        make_plant(two_link_urdf(tmp_path / "all.urdf", actuated=("j1", "j2")))


def test_urdf_floating_base(tmp_path):
    path = two_link_urdf(tmp_path / "float.urdf", actuated=("j2",), fixed_base=False)
    with pytest.raises(RobotDescriptionError, match="floating base"):
        make_plant(path)


@pytest.mark.parametrize("joint_type,message", [
    ("planar", "joint 'j1' of type 'planar' is not supported"),
    ("ball", "custom joint type"),
])
def test_urdf_unsupported_joint_type(tmp_path, joint_type, message):
    path = two_link_urdf(tmp_path / f"{joint_type}.urdf", first=joint_type, actuated=("j2",))
    with pytest.raises(RobotDescriptionError, match=message):
        make_plant(path)


def test_urdf_errors_on_the_command_line(tmp_path, capsys):
    path = two_link_urdf(tmp_path / "all.urdf", actuated=("j1", "j2"))
    assert_one_line_error(capsys, ["describe", str(path)], "every joint is actuated")
    bad = tmp_path / "bad.urdf"
    bad.write_text("not xml at all <")
    assert_one_line_error(capsys, ["describe", str(bad)], "bad.urdf is not valid XML")


# ----------------------------------------------------------------------------- partition and options

@pytest.fixture(scope="module")
def leg3_model():
    return MultibodyDynamics("leg3")


@pytest.mark.parametrize("q_au,message", [
    (["theta9"], "q_au: unknown joint 'theta9'"),
    (["theta3"], "q_au joint 'theta3' is not an actuated joint"),
    (["theta1", "theta2"], "exactly m = 1 distinct actuated joints"),
    ([], "exactly m = 1 distinct actuated joints"),
])
def test_peic_q_au(leg3_model, q_au, message):
    with pytest.raises(PartitionError, match=message):
        make_eic_family_controller("peic", leg3_model, EicGains(), 200.0, q_au=q_au)


def test_peic_q_au_on_the_command_line(capsys, tmp_path):
    run = ["run", "leg3-peic", "--duration", "0.01", "--no-plots", "--quiet", "--out", str(tmp_path)]
    assert_one_line_error(capsys, run + ["--set", "q_au=[theta9]"], "q_au: unknown joint 'theta9'")
    assert_one_line_error(capsys, run + ["--set", "q_au=[theta3]"], "'theta3' is not an actuated joint")
    assert not (tmp_path / "log.npz").exists()
    assert_one_line_error(capsys, ["show", "leg3-peic", "--set", "q_au=theta2"], "q_au' needs a list")


@pytest.mark.parametrize("variant", ["eic", "neic", "peic"])
def test_eic_family_for_n_less_than_m_points_to_ceic(variant):
    model = MultibodyDynamics("triple_cart")
    assert (model.n, model.m) == (1, 3)
    with pytest.raises(PartitionError, match=r"n >= m \(here n = 1, m = 3\): use CEIC"):
        make_eic_family_controller(variant, model, EicGains(), 200.0, q_au=["x"])


def test_ceic_for_n_at_least_m_points_to_the_eic_family():
    from eic_drake.controllers.ceic import CascadeGains, CascadeLaw, CeicController

    gains = CascadeGains([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    for robot in ("furuta", "leg3"):
        with pytest.raises(PartitionError, match="n < m .*use the EIC family"):
            CeicController(MultibodyDynamics(robot), gains, 200.0)
        with pytest.raises(PartitionError, match="n < m .*use the EIC family"):
            CascadeLaw(MultibodyDynamics(robot))


def test_ceic_options():
    from eic_drake.controllers.ceic import CascadeGains, CeicController

    model = MultibodyDynamics("triple_cart")
    good = CascadeGains([0.8, 35.0, 38.0, 50.0], [2.5, 3.5, 4.85, 15.0])
    for rate in (0.0, -200.0, float("nan")):
        with pytest.raises(ConfigurationError, match="control rate must be positive"):
            CeicController(model, good, rate)
    with pytest.raises(ConfigurationError, match="gain a2 must be positive and finite"):
        CeicController(model, CascadeGains([0.8, 35.0, -38.0, 50.0], good.b), 200.0)
    with pytest.raises(ConfigurationError, match="CEIC needs 4 gains b0..b3"):
        CeicController(model, CascadeGains(good.a, [2.5, 3.5]), 200.0)
    with pytest.raises(PartitionError, match="order: unknown coordinate 'theta9'"):
        CeicController(model, good, 200.0, order=["x", "theta1", "theta9", "theta3"])


def test_ceic_options_on_the_command_line(capsys, tmp_path):
    assert_one_line_error(capsys, ["show", "cart3-ceic", "--set", "a1=-1"], "gain a1 must be positive and finite")
    assert_one_line_error(capsys, ["show", "cart3-ceic", "--set", "b2=.nan"], "gain b2 must be positive and finite")
    assert_one_line_error(capsys, ["show", "cart3-ceic", "--set", "rate=0"], "'rate' must be positive")
    assert_one_line_error(capsys, ["run", "cart3-ceic", "--duration", "0.01", "--no-plots", "--quiet",
                                   "--out", str(tmp_path), "--set", "order=[x, theta1, theta9, theta3]"],
                          "unknown coordinate 'theta9'")


@pytest.mark.parametrize("alpha", [0.0, -1.0, float("nan")])
def test_neic_alpha_must_be_positive(alpha):
    with pytest.raises(ConfigurationError, match="alpha > 0"):
        NeicChoice(2, 1, alpha)


def test_neic_alpha_on_the_command_line(capsys):
    assert_one_line_error(capsys, ["show", "leg3-neic", "--set", "alpha=0"], "alpha must be positive and finite, got 0")


@pytest.mark.parametrize("gains,message", [
    (EicGains(kp1=-1.0), "gain kp1 must be positive and finite"),
    (EicGains(kd1=0.0), "gain kd1 must be positive and finite"),
    (EicGains(kp2=float("inf")), "gain kp2 must be positive and finite"),
    (EicGains(kd2=float("nan")), "gain kd2 must be positive and finite"),
    (EicGains(kp1=[1.0, 2.0, 3.0]), "gain kp1 needs 1 or 2 values, got 3"),
])
def test_gains_must_be_positive_finite(leg3_model, gains, message):
    with pytest.raises(ConfigurationError, match=message):
        make_eic_family_controller("peic", leg3_model, gains, 200.0, q_au=["theta2"])


@pytest.mark.parametrize("setting,message", [
    ("gains.kp1=-1", "gain 'kp1' must be positive and finite, got -1 (allowed 0 < gains.kp1 <= 1e+09)"),
    ("gains.kd2=.nan", "gain 'kd2' must be positive and finite, got nan"),
    ("gains.kp2=.inf", "gain 'kp2' must be positive and finite, got inf"),
])
def test_gains_on_the_command_line(capsys, setting, message):
    assert_one_line_error(capsys, ["show", "furuta-eic", "--set", setting], message)


@pytest.mark.parametrize("rate", [0.0, -400.0, float("nan"), float("inf")])
def test_control_rate_must_be_positive(rate):
    model = MultibodyDynamics("furuta")
    with pytest.raises(ConfigurationError, match="control rate must be positive"):
        EicFamilyController(model, EicChoice(1, 1), EicGains(), rate)
    if np.isfinite(rate):
        with pytest.raises(ConfigurationError, match="control rate must be positive"):
            build_closed_loop("furuta", lambda p: None, rate=rate, gap=gap_preset("none"), seed=0,
                              reference_terms=[[]], input_limit=10.0, estimator_bandwidth=150.0)


def test_control_rate_on_the_command_line(capsys):
    assert_one_line_error(capsys, ["show", "furuta-eic", "--set", "rate=0"], "'rate' must be positive")


# ----------------------------------------------------------------------------- nominal model (C1-C2)

@pytest.fixture(scope="module")
def furuta_partition():
    return partition_of(make_plant("furuta"))


def test_nominal_model_is_checked_when_built(furuta_partition):
    """The paper's S^n1 passes; each broken variant names its failure (docs/gp.md, C1–C2)."""
    assert nominal_model("n1", furuta_partition).n == 1
    cases = [
        (lambda q: np.eye(3), "must be 2x2, got \\(3, 3\\)"),
        (lambda q: np.ones(2), "must be 2x2, got \\(2,\\)"),
        (lambda q: np.array([[1.0, 0.5], [0.2, 1.0]]), "not symmetric"),
        # indefinite where |cos q2| > 0.5: fails at a sampled state, not at q = 0 only
        (lambda q: np.array([[1.0, 2 * np.cos(q[1])], [2 * np.cos(q[1]), 1.0]]), "not positive definite at q ="),
        (lambda q: np.array([[1.0, 0.0], [0.0, np.nan]]), "not finite"),
    ]
    for D_fn, message in cases:
        with pytest.raises(ModelError, match=message):
            NominalDynamics(furuta_partition, D_fn, furuta_sn1_H)
    with pytest.raises(ModelError, match="H̄\\(q, q̇\\) must have 2 entries"):
        NominalDynamics(furuta_partition, lambda q: np.eye(2), lambda q, v: np.zeros(3))


def test_nominal_model_unknown_name(furuta_partition):
    with pytest.raises(ConfigurationError, match="unknown nominal model 'n3': use one of n1, n2, leg3"):
        nominal_model("n3", furuta_partition)


# ----------------------------------------------------------------------------- run time

class NanAfter(ControllerBase):
    """A controller that holds zero and then emits NaN from ``t_nan`` on (a broken user block)."""

    def __init__(self, partition, t_nan: float, rate: float = 400.0):
        super().__init__(MultibodyDynamics("furuta"), rate, DiagnosticsLayout([("nothing", None)]))
        self.t_nan = t_nan

    def step(self, context, x, ref, acc, var, u, diagnostics, memory):
        u[:] = np.nan if context.get_time() >= self.t_nan - 1e-9 else 0.0


def test_non_finite_input_ends_the_run_as_diverged_with_its_log():
    loop = build_closed_loop("furuta", lambda p: NanAfter(p, 0.3), rate=400.0, gap=gap_preset("none"), seed=0,
                             reference_terms=[[]], input_limit=10.0, estimator_bandwidth=150.0)
    log = simulate(loop, 2.0, [0.0, 0.01], [0.0, 0.0], unactuated_bound=1e6)
    assert log.status == "diverged"
    assert "non-finite input" in log.reason
    assert log.diverged_at == pytest.approx(0.3, abs=1e-9)
    assert log.t[-1] == pytest.approx(log.diverged_at)
    before = log.t < 0.3 - 1e-9
    assert before.sum() == 120 and np.all(np.isfinite(log.state[before]))
    assert np.isnan(log.u[-1]).all()


def test_non_finite_initial_state_is_refused(capsys):
    loop = build_closed_loop("furuta", lambda p: NanAfter(p, 1.0), rate=400.0, gap=gap_preset("none"), seed=0,
                             reference_terms=[[]], input_limit=10.0, estimator_bandwidth=150.0)
    with pytest.raises(ConfigurationError, match="initial state is not finite"):
        simulate(loop, 1.0, [0.0, np.nan], [0.0, 0.0])
    assert_one_line_error(capsys, ["run", "furuta-eic", "--duration", "0.1", "--no-plots", "--quiet",
                                   "--set", "initial_state.theta2=.nan"],
                          "'initial_state.theta2' must be finite, got nan (allowed -1000 <= initial_state.theta2")


class NanBeyond(MultibodyDynamics):
    """The Furuta's physical model, but NaN once the arm passes ``limit`` rad (a broken model)."""

    def __init__(self, limit, actuator):
        super().__init__("furuta", actuator=actuator)
        self.limit = limit

    def _nan(self, q_p):
        return abs(float(q_p[0])) > self.limit

    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        D, H = super().plant_dynamics(q_p, v_p, vdot_p)
        return (D, H * np.nan) if self._nan(q_p) else (D, H)

    def generalized_force(self, q, v, vdot):
        tau = super().generalized_force(q, v, vdot)
        return tau * np.nan if self._nan(self.coordinates.to_plant(q)) else tau


def test_eic_never_emits_nan_when_its_model_does():
    """The controller holds its last input, flags the sample, and the run ends with its log."""
    from eic_drake.motor import DcMotorParameters

    scenario = make_scenario("furuta-eic", {"gap": "none", "disturbance": None}, duration=3.0)
    actuator = DcMotorParameters(voltage_limit=scenario.input_limit).actuator_map()
    setup = build_eic_setup(scenario, model=NanBeyond(0.2, actuator))
    result = run_setup("nan-model", scenario, setup)
    a = result.arrays
    names = [str(x) for x in a["diagnostics_names"]]
    flag = a["diagnostics"][:, names.index("bem_converged")]
    broken = np.abs(a["q"][:, 0]) > 0.25
    assert broken.any(), "the arm never reached the broken region"
    assert np.all(np.isfinite(a["u"]))
    assert np.all(flag[1:][broken[1:]] < 0.5)
    assert result.metrics["bem_failures"] >= int(broken.sum()) - 2
    assert log_is_complete(a, result.metrics, scenario.duration, 1 / scenario.rate)


def test_damped_inverse_at_rank_loss():
    A = np.zeros((1, 2))
    inv, sigma, damped = damped_right_inverse(A, 0.1)
    assert damped and sigma == 0.0 and np.all(np.isfinite(inv))
    A = np.array([[1e-4, 0.0], [0.0, 1e-4]])
    inv, sigma, damped = damped_right_inverse(A, 1e-2)
    assert damped and np.all(np.isfinite(inv)) and np.abs(inv).max() < 1.0 / 1e-2
    choice = PeicChoice(2, 1, ["theta1", "theta2"], ["theta2"])
    qdd, sigma, damped = choice.choose(np.array([[1.0, 0.0]]), np.eye(1), np.ones(1), np.zeros(1),
                                       np.zeros(2), np.zeros((2, 1)), 0.01)
    assert damped and sigma == 0.0 and np.all(np.isfinite(qdd))


def test_dua_rank_loss_with_the_pendulum_horizontal():
    """Furuta with the pendulum at 89.7°: D_ua = −m_p L_r l_p cos θ2 ≈ 0 (docs/controllers.md)."""
    result = run_experiment("furuta-eic", {"gap": "none", "disturbance": None, "unactuated_bound": 3.2,
                                           "initial_state": {"theta2": 1.565}}, duration=0.05)
    a = result.arrays
    names = [str(x) for x in a["diagnostics_names"]]
    damped = a["diagnostics"][:, names.index("Dua_damped")]
    sigma = a["diagnostics"][:, names.index("sigma_min_Dua")]
    assert damped[1] == 1.0 and 0.0 < sigma[1] < 1e-4
    assert result.metrics["dua_damped_samples"] >= 1
    assert np.all(np.isfinite(a["u"])) and np.all(np.isfinite(a["diagnostics"]))


def test_bem_not_converging_keeps_last_good_value_and_counts(tmp_path, furuta_partition):
    """S^n2 has a constant D̄ and H̄ = 0: Γ0 = D̄_ua v_ext has no root in q_u (C3 fails)."""
    scenario = make_scenario("furuta-eic", {"gap": "none", "disturbance": None, "unactuated_bound": 3.2},
                             duration=0.1)
    setup = build_eic_setup(scenario, model=nominal_model("n2", furuta_partition))
    q0 = setup.q0.copy()
    q0[1] = 0.02
    setup.q0 = q0
    result = run_setup("bem-fails", scenario, setup)
    a = result.arrays
    names = [str(x) for x in a["diagnostics_names"]]
    flag = a["diagnostics"][:, names.index("bem_converged")]
    assert np.all(flag[1:] == 0.0)
    # the warm start (the initial q_u) is kept: the last good value
    assert np.allclose(a["q_bem"][1:, 0], 0.02, atol=1e-12)
    save_result(result, tmp_path, plots=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["bem_failures"] == len(a["t"]) - 1 > 30


# ----------------------------------------------------------------------------- files and folders

@pytest.mark.parametrize("setting,message", [
    ("no_such_key=1", "unknown scenario key 'no_such_key'"),
    ("gains.kp9=1", "unknown scenario key 'gains.kp9' (known: kp1, kd1, kp2, kd2)"),
    ("disturbance.force=1", "unknown scenario key 'disturbance.force'"),
    ("gap_options.backlash=1", "unknown reality-gap option 'backlash'"),
    ("duration=abc", "scenario key 'duration' needs a number, got 'abc' (allowed 0 < duration <= 100000 s)"),
    ("seed=1.5", "'seed' needs an integer, got 1.5 (allowed integer 0 <= seed < 4294967296)"),
    ("input_limit=[1, 2]", "scenario key 'input_limit' needs a number, got [1, 2]"),
    ("gains=5", "scenario key 'gains' needs a mapping"),
    ("reference=5", "scenario key 'reference' needs a mapping"),
    ("disturbance=0.1", "scenario key 'disturbance' needs a mapping"),
    ("gap_options.noise_std=loud", "scenario key 'gap_options.noise_std' needs a number, got 'loud'"),
    ("novalue", "--set needs KEY=VALUE"),
])
def test_set_key_unknown_or_wrong_type(capsys, setting, message):
    assert_one_line_error(capsys, ["show", "furuta-eic", "--set", setting], message)


def test_unwritable_output_folder_fails_before_simulating(tmp_path, capsys, monkeypatch):
    import eic_drake.experiment as experiment

    calls = []
    monkeypatch.setattr(experiment, "run_setup", lambda *a, **k: calls.append(a))
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "results"
    assert_one_line_error(capsys, ["run", "furuta-eic", "--out", str(out), "--no-plots"],
                          f"output folder '{out}' cannot be written")
    with pytest.raises(ConfigurationError, match="cannot be written"):
        run_experiment("furuta-eic", duration=0.1, out_dir=out)
    assert_one_line_error(capsys, ["faults", "furuta-eic", "--out", str(out), "--quiet"], "cannot be written")
    assert calls == []


def test_console_script_prints_one_line_and_exits_2(tmp_path):
    """Through the installed ``eic-drake`` script (a real process)."""
    script = Path(sys.executable).with_name("eic-drake")
    assert script.is_file(), f"console script not installed next to {sys.executable}"
    proc = subprocess.run([str(script), "show", "furuta-eic", "--set", "gains.kp1=0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("eic-drake: error: gain 'kp1' must be positive and finite, got 0 "
                                   "(allowed 0 < gains.kp1 <= 1e+09)")
    path = two_link_urdf(tmp_path / "none.urdf", actuated=())
    proc = subprocess.run([str(script), "describe", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no actuated joint" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


# ----------------------------------------------------------------------------- GP models

def small_gp(platform="furuta", nominal="n1", spread=0.3, seed=0):
    """A GP residual on x = [q; q̇; q̈] of the Furuta (6 inputs, 2 outputs), data in ±spread."""
    from eic_drake.gp.regression import GpResidual

    rng = np.random.default_rng(seed)
    X = rng.uniform(-spread, spread, (40, 6))
    Y = 1e-3 * np.column_stack([np.sin(X[:, 0] / spread) + X[:, 2] / spread, X[:, 1] / spread])
    return GpResidual(X, Y, np.ones((2, 6)), np.ones(2), np.full(2, 1e-2), X.mean(0), X.std(0),
                      Y.mean(0), Y.std(0), metadata={"platform": platform, "nominal": nominal})


def test_gp_model_file_of_another_platform_or_corrupted(tmp_path):
    from eic_drake.errors import ModelFileError
    from eic_drake.gp.regression import GpResidual

    gp = small_gp()
    path = gp.save(tmp_path / "furuta_gp.npz")
    x = gp.X[3]
    assert np.allclose(GpResidual.load(path, platform="furuta", nominal="n1").mean(x), gp.mean(x))
    with pytest.raises(ModelFileError, match="trained on platform 'furuta', not 'leg3'"):
        GpResidual.load(path, platform="leg3")
    with pytest.raises(ModelFileError, match="trained for nominal model 'n1', not 'n2'"):
        GpResidual.load(path, platform="furuta", nominal="n2")
    with pytest.raises(ModelFileError, match="does not exist"):
        GpResidual.load(tmp_path / "nowhere.npz")
    raw = path.read_bytes()
    cases = {"garbage.npz": b"this is not a zip file" * 10, "truncated.npz": raw[: len(raw) // 2]}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ModelFileError, match="corrupted or not an .npz file"):
            GpResidual.load(tmp_path / name)
    np.savez(tmp_path / "foreign.npz", weights=np.ones(3))
    with pytest.raises(ModelFileError, match="not an eic-drake GP model \\(missing X, Y"):
        GpResidual.load(tmp_path / "foreign.npz")
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["Y"] = arrays["Y"] + 1e-3  # a flipped value: the stored weights no longer match
    np.savez(tmp_path / "tampered.npz", **arrays)
    with pytest.raises(ModelFileError, match="tampered.npz.* is corrupted: "):
        GpResidual.load(tmp_path / "tampered.npz")


def test_gp_far_from_its_data_raises_variance_gains_and_a_flag():
    """Near the data Σ is small; far away it tends to the prior bound, the flag is set, gains rise."""
    from eic_drake.controllers.eic import VarianceGains
    from eic_drake.gp.estimator import GpEstimator

    gp = small_gp()
    block = GpEstimator(gp)
    ctx = block.CreateDefaultContext()
    bound = gp.variance_bound()
    results = {}
    for label, x in (("near", gp.X[5]), ("far", gp.X[5] + 5.0)):
        block.GetInputPort("x").FixValue(ctx, x)
        results[label] = (block.GetOutputPort("variance").Eval(ctx).copy(),
                          block.GetOutputPort("far_from_data").Eval(ctx).copy())
    (var_near, flag_near), (var_far, flag_far) = results["near"], results["far"]
    assert np.all(var_near < 0.1 * bound) and np.all(flag_near == 0.0)
    assert np.allclose(var_far, bound, rtol=1e-6) and np.all(flag_far == 1.0)
    with pytest.raises(ConfigurationError, match="far_fraction"):
        GpEstimator(gp, far_fraction=0.0)

    ctrl = EicFamilyController(MultibodyDynamics("furuta"), EicChoice(1, 1), EicGains(10, 3, 1000, 100), 400.0,
                               variance_gains=VarianceGains(50, 10, 500, 200))
    names = ctrl.diagnostics_names
    gains = {}
    for label in ("near", "far"):
        c = ctrl.CreateDefaultContext()
        ctrl.GetInputPort("estimated_state").FixValue(c, np.zeros(4))
        ctrl.GetInputPort("reference").FixValue(c, np.zeros(3))
        ctrl.GetInputPort("estimated_acceleration").FixValue(c, np.zeros(2))
        ctrl.GetInputPort("variance").FixValue(c, results[label][0])
        diag = ctrl.EvalUniquePeriodicDiscreteUpdate(c).get_vector(1).CopyToVector()
        gains[label] = np.array([diag[names.index(f"{g}_hat[{j}]")] for g, j in
                                 (("kp1", "theta1"), ("kd1", "theta1"), ("kp2", "theta2"), ("kd2", "theta2"))])
    assert np.all(gains["far"] > gains["near"])
    assert np.allclose(gains["far"], np.array([10, 3, 1000, 100]) + np.array([50, 10, 500, 200]) * var_far[[0, 0, 1, 1]])


def test_gp_run_far_from_its_data_is_flagged_in_the_log_and_metrics():
    """A GP trained on a tiny region: the closed loop leaves it at once, every sample is flagged."""
    from eic_drake.controllers.eic import VarianceGains
    from eic_drake.dynamics import CorrectedDynamics
    from eic_drake.eic_setup import physical_model
    from eic_drake.gp.estimator import gp_extra
    from eic_drake.motor import DcMotorParameters

    scenario = make_scenario("furuta-eic", {"gap": "none", "disturbance": None}, duration=0.5)
    motor = DcMotorParameters(voltage_limit=scenario.input_limit)
    gp = small_gp(spread=1e-3)
    model = CorrectedDynamics(physical_model(scenario, motor), gp)
    setup = build_eic_setup(scenario, model=model, variance_gains=VarianceGains(50, 10, 500, 200),
                            extra=gp_extra(gp))
    result = run_setup("gp-far", scenario, setup)
    a, metrics = result.arrays, result.metrics
    assert metrics["status"] == "ok"
    far = np.any(a["gp_far"] > 0.5, axis=1)
    assert far[len(far) // 2:].all() and metrics["gp_far_samples"] == int(far.sum())
    names = [str(x) for x in a["diagnostics_names"]]
    kp1_hat = a["diagnostics"][far, names.index("kp1_hat[theta1]")]
    assert np.all(kp1_hat[1:] > 10.0 + 0.5 * 50 * gp.variance_bound()[0])


# ============================================================================= issue 16 catalogue
# Generated from the schema (eic_drake.schema): every number-valued scenario key of every
# scenario class × {wrong type, out of range, non-finite}; the reproductions of issue 16;
# file inputs × {missing, empty, truncated, wrong format, unreadable}; a full disk.
# Signals are in tests/test_signals.py (real processes).

import errno  # noqa: E402

import eic_drake.io as eio  # noqa: E402
from eic_drake.errors import DiskFullError  # noqa: E402
from eic_drake.experiment import experiments  # noqa: E402
from eic_drake.io import verify_folder  # noqa: E402
from eic_drake.schema import OPTION_LIMITS, leaf_keys, limit_of  # noqa: E402


def _representatives():
    """One experiment per scenario class (the schema is per class)."""
    seen = {}
    for name, exp in sorted(experiments().items()):
        seen.setdefault(type(exp.default()).__name__, name)
    return sorted(seen.values())


def _bad_out_of_range(lim, hint):
    if lim is None:
        return "1e300"
    if lim.hi is not None:
        value = lim.hi * 10 if lim.hi > 0 else lim.hi + 1
        return str(int(value)) if lim.integer or hint is int else repr(float(value))
    return str(int(lim.lo) - 1) if (lim.integer or hint is int) else repr(float(lim.lo) - 1.0)


def _set_text(path, value, bad: str) -> str:
    """``--set`` text putting ``bad`` at ``path`` (for ``NAME.*``: the first number of the list)."""
    if not path.endswith(".*"):
        return f"{path}={bad}"
    data = json.loads(json.dumps(value))
    node = data
    while isinstance(node[0], list):
        node = node[0]
    node[0] = "@@"
    return f"{path[:-2]}={json.dumps(data).replace(chr(34) + '@@' + chr(34), bad)}"


def _catalogue_cases():
    cases = []
    for name in _representatives():
        scenario = experiments()[name].default()
        leaves = leaf_keys(scenario)
        leaves += [(f"initial_velocity.{j}", float, 0.0) for j in list(scenario.initial_state)[:1]]
        for path, hint, value in leaves:
            lim = limit_of(path)
            key = path[:-2] if path.endswith(".*") else path
            cases.append((name, key, "wrong type", _set_text(path, value, "abc"), "needs"))
            cases.append((name, key, "non-finite", _set_text(path, value, ".nan"), "nan"))
            cases.append((name, key, "out of range", _set_text(path, value, _bad_out_of_range(lim, hint)),
                          "allowed"))
    return cases


CATALOGUE = _catalogue_cases()


def _message_ok(text: str, key: str, fragment: str) -> bool:
    lines = text.strip().splitlines()
    return len(lines) == 1 and key.split(".")[-1] in lines[0] and fragment in lines[0]


def test_every_scenario_key_rejects_wrong_type_out_of_range_and_non_finite(capsys, tmp_path, monkeypatch):
    """Each case: one line naming the key (and the range), exit 2, nothing built or written.

    ``furuta-eic``'s cases go through the command line (``run``), the other scenario
    classes' through :func:`make_scenario` (the same validation, without the parser).
    """
    import eic_drake.experiment as experiment
    from eic_drake.scenario import parse_overrides

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(experiment, "run_setup", lambda *a, **k: pytest.fail("simulated a rejected scenario"))
    assert len(CATALOGUE) > 900
    bad = []
    for name, key, kind, setting, fragment in CATALOGUE:
        if name == "furuta-eic":
            code, _, err = run_cli(capsys, "run", name, "--no-plots", "--quiet", "--set", setting)
            ok = code == 2 and err.startswith("eic-drake: error: ") and _message_ok(err, key, fragment)
        else:
            try:
                make_scenario(name, parse_overrides([setting]))
                ok, err = False, "accepted"
            except ConfigurationError as exc:
                err = str(exc)
                ok = _message_ok(err, key, fragment)
        if not ok:
            bad.append((name, kind, setting, err.strip()[:200]))
    assert bad == []
    assert list(tmp_path.iterdir()) == []  # no results/ folder for any rejected run


def test_catalogue_messages_name_key_value_and_range(capsys):
    cases = [
        (["--set", "actuated_bound=.nan"], "'actuated_bound' must be positive and finite, got nan "
                                           "(allowed 0 < actuated_bound <= 1e+06)"),
        (["--set", "actuated_bound=-1"], "'actuated_bound' must be positive and finite, got -1"),
        (["--duration", "1e9"], "--duration = 1e+09 is too large (allowed 0 < --duration <= 100000 s)"),
        (["--set", "duration=1e9"], "'duration' = 1e+09 is too large (allowed 0 < duration <= 100000 s)"),
        (["--seed", "-1"], "--seed must be non-negative and finite, got -1 (allowed integer 0 <= --seed < 4294967296)"),
        (["--seed", "4294967296"], "--seed = 4294967296 is too large"),
        (["--set", "seed=true"], "scenario key 'seed' needs an integer, got True"),
        (["--set", "gains=null"], "scenario key 'gains' needs a mapping"),
        (["--set", "robot=1"], "scenario key 'robot' needs a string, got 1"),
        (["--set", "gap_options.encoder_counts=2.5"], "'gap_options.encoder_counts' needs an integer, got 2.5"),
        (["--wall-limit", "0"], "--wall-limit must be positive and finite, got 0"),
        (["--wall-limit", "inf"], "--wall-limit must be positive and finite, got inf"),
    ]
    for extra, message in cases:
        assert_one_line_error(capsys, ["show", "furuta-eic", *extra], message)
    code, out, _ = run_cli(capsys, "show", "furuta-eic", "--wall-limit", "5")
    assert code == 0 and "wall_limit: 5.0" in out


@pytest.mark.parametrize("verb", [
    ["run", "furuta-eic"], ["montecarlo", "furuta-eic", "--runs", "2"], ["train", "furuta", "--out", "m.npz"],
    ["reproduce", "table1"], ["roa"]])
def test_negative_seed_on_every_verb_is_one_line(capsys, tmp_path, monkeypatch, verb):
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(capsys, [*verb, "--seed", "-1"], "--seed must be non-negative and finite, got -1")
    assert list(tmp_path.iterdir()) == []


def test_every_numeric_option_is_range_checked(capsys):
    """Every verb's option named in OPTION_LIMITS gets its parser check (none escapes to argparse)."""
    import argparse

    parser = cli.build_parser()
    checked = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for verb, sub in action.choices.items():
                for a in sub._actions:
                    if a.dest in OPTION_LIMITS and a.option_strings:
                        assert a.type not in (int, float), (verb, a.dest)
                        checked.append((verb, a.option_strings[-1]))
    assert ("montecarlo", "--runs") in checked and ("run", "--wall-limit") in checked
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "0"], "--runs = 0 is too small")
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "2.5"], "--runs needs an integer, got '2.5'")
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "2", "--workers", "0"], "--workers")
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "2", "--box-actuated", "nan"],
                          "--box-actuated must be non-negative and finite, got nan")
    assert_one_line_error(capsys, ["run"], "the following arguments are required: NAME")
    assert_one_line_error(capsys, ["run", "furuta-eic", "--no-such-option"], "unrecognized arguments")


def test_unknown_experiment_creates_no_folder(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(capsys, ["run", "no-such-exp"], "unknown experiment 'no-such-exp'")
    assert_one_line_error(capsys, ["montecarlo", "no-such-exp", "--runs", "2"], "unknown experiment")
    assert_one_line_error(capsys, ["run", "furuta-eic", "--set", "rate=-1"], "'rate' must be positive")
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "2", "--set", "rate=-1"],
                          "'rate' must be positive")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- library entry points

@pytest.fixture(scope="module")
def furuta_loop():
    scenario = make_scenario("furuta-eic", {"gap": "none", "disturbance": None}, duration=0.05)
    return experiments()["furuta-eic"].build(scenario).loop


@pytest.mark.parametrize("kwargs,message", [
    (dict(q0=[0, 0, 0], v0=[0, 0]), r"q0 \(initial positions\) needs 2 values \(theta1, theta2\), got 3"),
    (dict(q0=[0, 0], v0=[0]), r"v0 \(initial velocities\) needs 2 values"),
    (dict(q0=[[0, 0]], v0=[0, 0]), r"q0 \(initial positions\) needs 2 values"),
    (dict(q0=["a", 0], v0=[0, 0]), "q0 .* needs 2 numbers"),
    (dict(q0=[0, np.inf], v0=[0, 0]), "initial state is not finite"),
    (dict(q0=[0, 0], v0=[0, 0], bem_guess=[np.nan]), r"bem_guess is not finite: \[nan\]"),
    (dict(q0=[0, 0], v0=[0, 0], bem_guess=[0.0, 0.0]), r"bem_guess needs 1 values \(theta2\), got 2"),
    (dict(q0=[0, 0], v0=[0, 0], duration=1e9), r"'duration' = 1e\+09 is too large"),
    (dict(q0=[0, 0], v0=[0, 0], duration=-1.0), "'duration' must be positive"),
    (dict(q0=[0, 0], v0=[0, 0], wall_limit=float("nan")), "'wall_limit' must be positive and finite"),
])
def test_simulate_raises_instead_of_a_drake_abort(furuta_loop, kwargs, message):
    """Each of these reached a Drake DEMAND (process exit) before; now an exception try/except sees."""
    kwargs = dict(kwargs)
    duration = kwargs.pop("duration", 0.01)
    with pytest.raises(ConfigurationError, match=message):
        simulate(furuta_loop, duration, **kwargs)


def _closed_loop_urdf(path: Path) -> Path:
    text = '<?xml version="1.0"?><robot name="loop"><link name="world"/>'
    text += "".join(_LINK.format(name=n, extra="") for n in ("a", "b"))
    text += _JOINT.format(name="j1", type="revolute", parent="world", child="a", xyz="0 0 0", axis="0 0 1")
    text += _JOINT.format(name="j2", type="revolute", parent="a", child="b", xyz="0.1 0 0", axis="1 0 0")
    text += _JOINT.format(name="j3", type="revolute", parent="world", child="b", xyz="0.1 0 0", axis="1 0 0")
    text += _TRANSMISSION.format(j="j1") + "</robot>"
    path.write_text(text)
    return path


def test_closed_kinematic_loop_is_one_line_everywhere(tmp_path, capsys, monkeypatch):
    path = _closed_loop_urdf(tmp_path / "loop.urdf")
    with pytest.raises(RobotDescriptionError, match="loop.urdf: the joints form a closed kinematic loop"):
        make_plant(path)
    with pytest.raises(RobotDescriptionError, match="closed kinematic loop"):
        build_closed_loop(str(path), lambda p: None, rate=400.0, gap=gap_preset("none"), seed=0,
                          reference_terms=[[]], input_limit=10.0, estimator_bandwidth=150.0)
    monkeypatch.chdir(tmp_path)
    for argv in (["describe", str(path)],
                 ["run", "furuta-eic", "--no-plots", "--quiet", "--out", "r", "--set", f"robot={path}",
                  "--set", "reference={}", "--set", "initial_state={}", "--set", "disturbance=null"],
                 ["montecarlo", "furuta-eic", "--runs", "2", "--out", "m", "--set", f"robot={path}",
                  "--set", "reference={}", "--set", "initial_state={}", "--set", "disturbance=null"]):
        assert_one_line_error(capsys, argv, "closed kinematic loop")
    assert not (tmp_path / "m").exists()


def test_dask_bad_scheduler_addresses_fail_in_one_line_within_the_timeout(capsys, tmp_path):
    """A bad address, a silent TCP server and a garbage-speaking one on 127.0.0.1 (issue 16: hung > 180 s)."""
    import socket
    import threading
    import time as _time

    pytest.importorskip("distributed")
    servers = {}
    for mode in ("silent", "garbage"):
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(4)
        servers[mode] = srv

        def serve(srv=srv, mode=mode):
            conns = []
            while True:
                try:
                    conn, _ = srv.accept()
                except OSError:
                    return
                conns.append(conn)
                if mode == "garbage":
                    conn.sendall(b"HTTP/1.1 200 OK\r\n\r\nnot dask at all" * 64)

        threading.Thread(target=serve, daemon=True).start()
    base = ["montecarlo", "furuta-eic", "--runs", "2", "--executor", "dask", "--timeout", "3", "--quiet",
            "--out", str(tmp_path / "mc")]
    try:
        assert_one_line_error(capsys, base + ["--scheduler", "garbage-address"],
                              "cannot connect to the Dask scheduler at 'garbage-address'")
        t0 = _time.perf_counter()
        port = servers["silent"].getsockname()[1]
        assert_one_line_error(capsys, base + ["--scheduler", f"tcp://127.0.0.1:{port}"],
                              f"no Dask scheduler answered at 'tcp://127.0.0.1:{port}' within 3 s")
        assert _time.perf_counter() - t0 < 8.0
        port = servers["garbage"].getsockname()[1]
        assert_one_line_error(capsys, base + ["--scheduler", f"tcp://127.0.0.1:{port}"], "is not a Dask scheduler")
        assert_one_line_error(capsys, base[:4] + ["--scheduler", "tcp://127.0.0.1:1"],
                              "--scheduler needs --executor dask")
    finally:
        for srv in servers.values():
            srv.close()
    assert not (tmp_path / "mc").exists()


# ----------------------------------------------------------------------------- file inputs

def _file_variants(tmp_path: Path, good: bytes, suffix: str) -> dict:
    """missing, empty, truncated, wrong format, unreadable (a folder: root reads any mode-000 file)."""
    out = {"missing": tmp_path / f"missing{suffix}"}
    for kind, content in (("empty", b""), ("truncated", good[: len(good) // 3]),
                          ("wrong format", b"\x89PNG\r\n\x1a\n" + bytes(range(256)))):
        p = tmp_path / f"{kind.replace(' ', '_')}{suffix}"
        p.write_bytes(content)
        out[kind] = p
    unreadable = tmp_path / f"unreadable{suffix}"
    unreadable.mkdir()
    out["unreadable"] = unreadable
    return out


@pytest.mark.parametrize("kind,message", [
    ("missing", "robot file not found"), ("empty", "is not valid XML"), ("truncated", "is not valid XML"),
    ("wrong format", "is not valid XML"), ("unreadable", "robot file not found")])
def test_urdf_file_inputs(tmp_path, capsys, kind, message):
    from eic_drake.robots import resolve_robot

    good = resolve_robot("furuta")[1].read_bytes()
    path = _file_variants(tmp_path, good, ".urdf")[kind]
    assert_one_line_error(capsys, ["describe", str(path)], message)
    assert_one_line_error(capsys, ["run", "furuta-eic", "--set", f"robot={path}", "--out", str(tmp_path / "o")],
                          message)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kind,message", [
    ("missing", "does not exist"), ("empty", "corrupted or not an .npz file"),
    ("truncated", "corrupted or not an .npz file"), ("wrong format", "corrupted or not an .npz file"),
    ("unreadable", "does not exist")])
def test_gp_model_file_inputs(tmp_path, kind, message):
    from eic_drake.errors import ModelFileError
    from eic_drake.gp.regression import GpResidual

    good = small_gp().save(tmp_path / "good.npz").read_bytes()
    path = _file_variants(tmp_path, good, ".npz")[kind]
    with pytest.raises(ModelFileError, match=message):
        GpResidual.load(path)


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "wrong format", "unreadable"])
def test_resume_study_file_inputs(tmp_path, capsys, kind):
    """``--resume`` reads study.json: each broken variant is one line, and nothing is run."""
    out = tmp_path / "mc"
    out.mkdir()
    good = json.dumps({"experiment": "furuta-eic", "base_seed": 0, "duration": 0.1, "overrides": {},
                       "box": {"actuated": 0.05, "unactuated": 0.05}}).encode()
    variant = _file_variants(tmp_path, good, ".json")[kind]
    if variant.exists():
        variant.rename(out / "study.json")
    assert_one_line_error(capsys, ["montecarlo", "furuta-eic", "--runs", "2", "--duration", "0.1",
                                   "--out", str(out), "--resume"], "--resume: no study to resume")
    assert not (out / "records.jsonl").exists()


def test_truncated_records_line_is_dropped_on_resume(tmp_path):
    path = tmp_path / "records.jsonl"
    eio.append_line(path, json.dumps({"index": 0}))
    eio.append_line(path, json.dumps({"index": 1}))
    with open(path, "ab") as f:
        f.write(b'{"index": 2, "stat')  # a line cut by a kill
    assert eio.read_lines(path) == [{"index": 0}, {"index": 1}]
    assert path.read_text().count("\n") == 2 and path.read_text().endswith("\n")


# ----------------------------------------------------------------------------- full disk

class _FullDisk:
    """``io._open`` replacement: the disk fills after ``limit`` bytes written in total."""

    def __init__(self, limit):
        self.limit = limit
        self.written = 0
        self.refused = None  # size of the write that did not fit

    def __call__(self, path, mode="wb"):
        outer = self
        f = open(path, mode)

        class Limited:
            def write(self, data):
                room = outer.limit - outer.written
                if len(data) > room:
                    outer.refused = len(data)
                    f.write(bytes(data)[:max(room, 0)])
                    outer.written = outer.limit
                    raise OSError(errno.ENOSPC, "No space left on device", str(path))
                outer.written += len(data)
                return f.write(data)

            def __getattr__(self, name):
                return getattr(f, name)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                f.close()

        return Limited()


@pytest.fixture(scope="module")
def short_run_bytes(tmp_path_factory):
    """Size of a 0.2 s run's log.npz (to fill the disk inside it or inside metrics.json)."""
    out = tmp_path_factory.mktemp("full")
    result = run_experiment("furuta-eic", {"gap": "none"}, duration=0.2, out_dir=out, plots=False)
    return (out / "log.npz").stat().st_size, result


@pytest.mark.parametrize("where", ["at byte 0", "inside log.npz", "inside metrics.json"])
def test_disk_full_during_run_says_so_and_leaves_no_partial_file(tmp_path, capsys, monkeypatch, short_run_bytes,
                                                                  where):
    log_bytes, _ = short_run_bytes
    limit = {"at byte 0": 0, "inside log.npz": log_bytes // 2, "inside metrics.json": log_bytes + 200}[where]
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    monkeypatch.setattr(eio, "_open", _FullDisk(limit))
    code, stdout, err = run_cli(capsys, "run", "furuta-eic", "--duration", "0.2", "--no-plots", "--quiet",
                                "--set", "gap=none", "--out", str(out))
    assert code == 1, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("eic-drake: error: disk full: ")
    assert "partial files removed" in err and "status" not in stdout
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # no log.npz, metrics.json, staging, temp


def test_disk_full_library_writers(tmp_path, monkeypatch, short_run_bytes):
    """save_result, the GP model (train: no m.npz.tmp.npz) and the records log under ENOSPC."""
    _, result = short_run_bytes
    monkeypatch.setattr(eio, "_open", _FullDisk(5000))
    with pytest.raises(DiskFullError, match="disk full"):
        save_result(result, tmp_path / "a", plots=False)
    assert list((tmp_path / "a").iterdir()) == []
    with pytest.raises(DiskFullError, match="disk full"):
        small_gp().save(tmp_path / "m.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]
    records = tmp_path / "records.jsonl"
    monkeypatch.setattr(eio, "_open", open)
    eio.append_line(records, json.dumps({"index": 0}))
    monkeypatch.setattr(eio, "_open", _FullDisk(3))
    with pytest.raises(DiskFullError):
        eio.append_line(records, json.dumps({"index": 1, "pad": "x" * 100}))
    assert records.read_text() == '{"index": 0}\n'  # cut back to the last complete record


def test_saved_run_names_its_files_with_checksums(tmp_path, short_run_bytes):
    """metrics.json is written last and lists log.npz with its sha256; a changed file is detected."""
    _, result = short_run_bytes
    paths = save_result(result, tmp_path, plots=False)
    assert [p.name for p in paths] == ["log.npz", "metrics.json"]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["files"]["log.npz"]["sha256"] == eio.sha256_of(tmp_path / "log.npz")
    assert verify_folder(tmp_path) == []
    with open(tmp_path / "log.npz", "r+b") as f:
        f.seek(100)
        f.write(b"\0\0\0\0")
    assert verify_folder(tmp_path) == ["log.npz does not match its checksum"]
    (tmp_path / "log.npz").unlink()
    assert verify_folder(tmp_path) == ["log.npz missing"]


def test_disk_full_during_a_study_keeps_the_complete_records(tmp_path, monkeypatch):
    """records.jsonl under ENOSPC: the study stops with DiskFullError, every kept line is a whole record."""
    from concurrent.futures import ThreadPoolExecutor

    from eic_drake.analysis.montecarlo import run_monte_carlo

    records = tmp_path / "records.jsonl"
    disk = _FullDisk(1500)  # room for one or two records, not four
    monkeypatch.setattr(eio, "_open", disk)
    with ThreadPoolExecutor(1) as pool, pytest.raises(DiskFullError, match="disk full"):
        run_monte_carlo("furuta-eic", 4, executor=pool, duration=0.05, progress=False, records_path=records)
    lines = records.read_text().splitlines()
    kept = len(records.read_bytes())
    # exactly the records that fitted: the next one's write is the one the full disk refused
    assert lines and len(lines) < 4 and records.read_text().endswith("\n")
    assert disk.refused is not None and kept + disk.refused > 1500
    assert len(records.read_bytes()) <= 1500  # only what fitted before the disk filled, no partial line
    assert [json.loads(line)["status"] for line in lines] == ["ok"] * len(lines)


def test_interrupt_before_the_simulation_leaves_no_empty_run_folder(tmp_path, monkeypatch):
    """A Ctrl-C that lands before the simulation starts has no log to keep: no half folder."""
    import eic_drake.experiment as experiment

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment, "run_setup", interrupted)
    with pytest.raises(KeyboardInterrupt):
        experiment.run_experiment("furuta-eic", duration=0.05, out_dir=tmp_path / "run", plots=False)
    assert not (tmp_path / "run").exists()
    (tmp_path / "kept").mkdir()  # a folder the user made stays
    with pytest.raises(KeyboardInterrupt):
        experiment.run_experiment("furuta-eic", duration=0.05, out_dir=tmp_path / "kept", plots=False)
    assert (tmp_path / "kept").is_dir()
