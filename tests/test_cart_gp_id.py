"""The triple cart's identified model (docs/gp.md#triple-cart-reproduce-ceic-gp): regressor, fit, URDF, data runs."""

import numpy as np
import pytest

from eic_drake.diagrams import cart3
from eic_drake.diagrams.cart3_data import data_runs
from eic_drake.diagrams.cart3_id import select_round
from eic_drake.dynamics import MultibodyDynamics
from eic_drake.errors import ConfigurationError, ModelError
from eic_drake.gap import gap_preset, parameter_factors
from eic_drake.gp import planar_id as pid
from eic_drake.gp.data import FALL_MARGIN
from eic_drake.robots import make_plant, urdf_directory


@pytest.fixture(scope="module")
def plant():
    return make_plant("triple_cart")


def true_parameters(plant, seed):
    """π of the simulated robot of the hardware gap's draw ``seed`` (gap.apply_parameter_errors)."""
    out = []
    for name, (fm, fj, fc) in parameter_factors(plant, gap_preset("hardware", "triple_cart"), seed).items():
        M = plant.GetBodyByName(name).default_spatial_inertia()
        I_cm = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()[1, 1] * fj
        m, c = M.get_mass() * fm, np.asarray(M.get_com()) * fc
        out += [m, m * c[0], m * c[2], I_cm + m * (c[0] ** 2 + c[2] ** 2)]
    return np.array(out)


def test_regressor_reproduces_drake_inverse_dynamics(plant):
    rng = np.random.default_rng(3)
    Q, V, A = rng.normal(size=(3, 20, 4))
    Y = pid.regressor(plant, Q, V, A)
    model = MultibodyDynamics(plant)
    ref = np.array([model.plant_generalized_force(q, v, a) for q, v, a in zip(Q, V, A)])
    assert np.max(np.abs(Y @ pid.nominal_parameters(plant) - ref)) < 1e-9 * np.max(np.abs(ref))


def test_momentum_form_equals_the_dynamics(plant):
    """d/dt(Y_p π) + Y_r π = Y π along a smooth trajectory (central differences in time)."""
    t = np.linspace(0.0, 1.0, 501)
    dt = t[1] - t[0]
    w = np.array([1.0, 2.0, 3.0, 1.5])
    Q = 0.4 * np.sin(np.outer(t, w))
    V = 0.4 * np.cos(np.outer(t, w)) * w
    A = -0.4 * np.sin(np.outer(t, w)) * w ** 2
    pi = pid.nominal_parameters(plant)
    p = pid.momentum_regressor(plant, Q, V) @ pi
    lhs = np.gradient(p, dt, axis=0)[5:-5] + (pid.rest_regressor(plant, Q, V) @ pi)[5:-5]
    rhs = (pid.regressor(plant, Q, V, A) @ pi)[5:-5]
    assert np.max(np.abs(lhs - rhs)) < 1e-3 * np.max(np.abs(rhs))


def test_identified_urdf_round_trip(plant, tmp_path):
    pi0 = pid.nominal_parameters(plant)
    names = [b.name() for b in pid.bodies_of(plant)]
    pi = pi0.copy()
    pi[4::4] *= [0.8, 1.2, 0.9]          # link masses
    pi[6::4] *= [0.85, 1.1, 0.95]        # first moments m c_z
    pi[7::4] *= [0.9, 1.15, 1.05]        # J_yy about the joint
    fit = pid.InertialFit(pi, pi0, np.zeros(8), names, 1, np.zeros(4), np.zeros(4), 0)
    path = pid.identified_urdf(urdf_directory() / "triple_cart.urdf", fit, tmp_path / "id.urdf")
    assert np.allclose(pid.nominal_parameters(make_plant(str(path))), pi, rtol=1e-8, atol=1e-10)
    bad = pi.copy()
    bad[12] = -0.1
    with pytest.raises(ModelError, match="link3"):
        pid.identified_urdf(urdf_directory() / "triple_cart.urdf",
                            pid.InertialFit(bad, pi0, np.zeros(8), names, 1, np.zeros(4), np.zeros(4), 0),
                            tmp_path / "bad.urdf")


def test_planar_check_refuses_the_furuta():
    with pytest.raises(ConfigurationError, match="planar identification"):
        pid.check_planar(make_plant("furuta"))


def test_select_round():
    ok, fell = (True, 0.05), (False, 2.0)
    assert select_round([[fell, fell], [(True, 0.3), (True, 0.2)], [(True, 0.1), (True, 0.1)]]) == 2
    assert select_round([[(True, 0.05), (True, 0.05)], [(True, 0.3), (True, 0.2)]]) == 0
    assert select_round([[fell, ok], [(False, 3.0), (False, 4.0)], [(False, 1.0), ok]]) == 0
    assert select_round([[fell, fell], [(False, 3.0), (False, 4.0)], [(False, 1.0), (False, 2.5)]]) == 1


@pytest.fixture(scope="module")
def seed1_runs():
    """Hardware gap, seed 1: the URDF's flat CEIC falls in every data run (about 2 s)."""
    s = cart3.cart3_ceic_gp_scenario()
    s.gap, s.seed = "hardware", 1
    s.validate()
    return s, data_runs(s, cart3.cart_model(s), (cart3.TUNED_A, cart3.TUNED_B), cart3.SMALL_INITIAL_STATE)


def test_fallen_data_run_keeps_its_samples_before_the_fall(seed1_runs):
    s, runs = seed1_runs
    for log, keep, keep_margin in runs:
        assert log.status == "diverged" and log.diverged_at < 5.0
        assert keep == np.searchsorted(log.t, log.diverged_at)
        assert keep_margin == np.searchsorted(log.t, log.diverged_at - FALL_MARGIN)
        assert 0 < keep_margin < keep <= len(log.t)


def test_fit_recovers_the_mass_error_from_falling_runs(seed1_runs, plant):
    """The fit moves the identifiable combinations from the URDF's values to the robot's: the
    total mass (the cart row's ``ẍ`` coefficient) and the links' first moments about the cart
    (``K_1 = h_1 + l_1 (m_2 + m_3)`` etc., the coefficients of the links' accelerations there)."""
    s, runs = seed1_runs
    segments = [pid.Segment(log.t[:k], log.estimate[:k, :4], log.u[:k]) for log, k, _ in runs]
    fit = pid.fit_inertial(plant, segments, 1.0 / s.rate)
    truth, pi0 = true_parameters(plant, 1), pid.nominal_parameters(plant)

    def total_mass(pi):
        return pi[0::4].sum()

    def moment_1(pi):  # link 1's first moment about the cart, links 2 and 3 at its tip (l1 = 0.402 m)
        return pi[6] + 0.402 * (pi[8] + pi[12])

    # The URDF is 17 % off on the total mass and 10 % on K_1 (this draw); the fit 2.4 % and 5 %.
    assert abs(total_mass(pi0) / total_mass(truth) - 1) > 0.15
    assert abs(total_mass(fit.pi) / total_mass(truth) - 1) < 0.05
    assert abs(moment_1(fit.pi) / moment_1(truth) - 1) < 0.75 * abs(moment_1(pi0) / moment_1(truth) - 1)
    assert np.all(fit.rmse < fit.rmse_urdf)


def test_ceic_gp_table_says_who_fell():
    """The ceic-gp table's verdicts: a seed where the physical row falls and the GP row balances is
    counted for the GP and says so."""
    from eic_drake.gp.tables import _write

    def rec(seed, bal, e, at=None):
        return {"seed": seed, "balanced": bal, "status": "ok" if bal else "diverged", "diverged_at": at,
                "errors": {"x": e}, "error_norm": e, "wall_s": 1.0}

    from eic_drake.gp.tables import summarize_row

    gp = summarize_row("flat CEIC (GP on the physical model)", "cart3-ceic-gp", {},
                       [rec(0, True, 0.02), rec(1, True, 0.10), rec(2, False, None, 3.25)], None)
    phys = summarize_row("flat CEIC (physical model)", "cart3-ceic-tuned", {},
                         [rec(0, True, 0.03), rec(1, False, None, 2.83), rec(2, True, 0.05)], None)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        record = _write("ceic-gp", Path(d), [gp, phys], 20.0, [0, 1, 2], 5.0)
    md = record["markdown"]
    assert gp["paired_e1"]["per_seed"] == {0: True, 1: True, 2: False}
    assert "seed 1: GP better (physical falls at 2.83 s, GP balances)" in md
    assert "seed 2: GP not better (GP falls at 3.25 s)" in md
    assert "seed 0: GP better (0.0200 against 0.0300)" in md
    # the same verdicts from the table read back from its JSON (seed keys become strings)
    import json

    from eic_drake.gp.tables import paired_verdicts

    back = json.loads(json.dumps(record["rows"]))
    again = "\n".join(paired_verdicts(back, "x"))
    assert "seed 1: GP better (physical falls at 2.83 s" in again and "seed 0: GP better" in again


@pytest.mark.parametrize("key, value, match", [("gp_formulation", "iv", "gp_formulation"),
                                               ("id_rounds", 0, "id_rounds"), ("id_prior", 0.0, "id_prior")])
def test_bad_identification_settings_are_named(key, value, match):
    s = cart3.cart3_ceic_gp_scenario()
    setattr(s, key, value)
    with pytest.raises(ConfigurationError, match=match):
        s.validate()
