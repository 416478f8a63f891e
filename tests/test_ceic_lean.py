"""The lean CEIC paths equal the f7be8a3 cascade bit for bit (docs/controllers.md#lean-ceic).

- the exact float maps of the coordinate change (``ceic/signed.py``) against numpy's products;
- the flat cascade's straight-line program (``ceic/program.py``) against the f7be8a3 loop
  step for m = 2 … 5 on random models, with exact zeros, a damped input and every history
  state;
- the controller's lean step against the f7be8a3 controller over wide random steps, with the
  gains changed on the context between steps, and on a model with viscous damping.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from eic_drake.controllers.ceic import CascadeGains, FlatCascade
from eic_drake.controllers.ceic.program import flat_program
from eic_drake.controllers.ceic.signed import signed_maps
from eic_drake.diagrams.cart3 import cart_model
from eic_drake.dynamics import MultibodyDynamics
from eic_drake.experiment import make_scenario

REFERENCE = Path(__file__).parent / "reference"
if str(REFERENCE) not in sys.path:
    sys.path.insert(0, str(REFERENCE))
import ceic_f7be8a3  # noqa: E402  (the frozen copy of the cascade)
from ceic_f7be8a3.flat import FlatCascade as FlatF7be8a3  # noqa: E402


def _wide(rng, size):
    """Random values over ten decades, signs mixed, some exact zeros."""
    x = rng.standard_normal(size) * 10.0 ** rng.uniform(-6, 3, size)
    x[rng.random(size) < 0.15] = 0.0
    return x


@pytest.mark.parametrize("pattern", ["absolute", "relative", "permutation", "identity"])
def test_signed_maps_equal_numpys_products_bit_for_bit(pattern):
    """``P q``, ``[P q; P v]``, ``(Pᵀ D) P`` and ``Pᵀ H`` in floats are numpy's values exactly."""
    N = 4
    P = {"absolute": np.array([[1., 0, 0, 0], [0, 1, 0, 0], [0, -1, 1, 0], [0, 0, -1, 1]]),  # the triple cart
         "relative": np.array([[1., 0, 0, 0], [0, 1, 0, 0], [0, 1, 1, 0], [0, 0, -1, -1]]),
         "permutation": np.eye(N)[[0, 2, 3, 1]],
         "identity": np.eye(N)}[pattern]
    maps = signed_maps(P)
    assert maps is not None
    P2 = np.zeros((2 * N, 2 * N))
    P2[:N, :N] = P
    P2[N:, N:] = P
    PT = P.T.copy()
    rng = np.random.default_rng(11)
    for _ in range(3000):
        q, v, h = _wide(rng, N), _wide(rng, N), _wide(rng, N)
        M = _wide(rng, (N, N))
        M = M + M.T
        assert maps.positions(q.tolist()) == (P @ q).tolist()
        assert maps.state(q.tolist(), v.tolist()) == (P2 @ np.concatenate((q, v))).tolist()
        assert maps.mass(M.tolist()) == (PT @ M @ P).tolist()
        assert maps.force(h.tolist()) == (h @ P).tolist()


def test_signed_maps_refuse_a_change_with_three_terms_or_a_scale():
    """Three terms in a row (order-dependent sums) or a non-unit entry: no float form (numpy is used)."""
    assert signed_maps(np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])) is None
    assert signed_maps(np.array([[1.0, 0.0], [0.0, 0.5]])) is None
    assert signed_maps(np.array([[1.0, 0.0], [1.0, 1.0]])) is not None


def _synthetic_pair(m, rng):
    """The f7be8a3 flat cascade and the live one on the same random chain constants (no model)."""
    N = m + 1
    C = rng.standard_normal((N, N)) * 10.0 ** rng.uniform(-1, 4, (N, 1))
    C[0] = np.r_[1.0, rng.standard_normal(m)]
    C[1:, 0] = np.where(rng.random(m) < 0.5, 0.0, rng.standard_normal(m))
    period = 1.0 / 500.0
    gain0 = float(rng.uniform(0.1, 10.0))
    objs = []
    for cls in (FlatF7be8a3, FlatCascade):
        law = object.__new__(cls)
        law.m, law.N, law.n, law.L = m, N, 1, N
        law.period = period
        law.flat_C = C
        law.flat_t = np.linalg.inv(C)[0]
        law._t1 = float(law.flat_t[1] / law.flat_t[0])
        law._Cu_inv = np.linalg.inv(C[1:, 1:])
        law._C_rows = C.tolist()
        law._C_col0 = C[:, 0].tolist()
        law._Bcol_list = [1.0] + [0.0] * m
        law._poly_cache = (None, None)
        law.flat_gain0 = gain0
        law.singular_tolerance = 1e-6
        off = 1 + 3 * m  # as CascadeCore lays the memory out for n = 1: samples, (prev, prev2, jac) per level
        law.mem = {"ref_acc": slice(off, off + 1), "ref_jerk": slice(off + 1, off + 2)}
        law._ref_slots = (law.mem["ref_acc"].start, law.mem["ref_jerk"].start)
        objs.append(law)
    objs[1]._program = flat_program(m, C, objs[1]._Cu_inv, objs[1]._Bcol_list)
    return objs


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_flat_program_equals_the_f7be8a3_loop_step_bit_for_bit(m):
    """Every output of the straight-line program equals the f7be8a3 loop step's, on random models
    with exact zeros in ``D`` (the skipped eliminations), a damped input, and samples 0, 1, 2."""
    rng = np.random.default_rng(100 + m)
    old, new = _synthetic_pair(m, rng)
    N = m + 1
    size = 3 + 3 * m
    damped_seen = zero_seen = 0
    for trial in range(400):
        Q = rng.standard_normal((N, N))
        D = Q @ Q.T + N * np.eye(N)
        if trial % 3 == 0:
            i, j = sorted(rng.choice(N, 2, replace=False))
            D[i, j] = D[j, i] = 0.0
            zero_seen += 1
        H = _wide(rng, N)
        qc, vc = _wide(rng, N) * 1e-2, _wide(rng, N)
        ref = rng.standard_normal(3)
        gains = np.abs(rng.standard_normal(2 * N)) * 10.0 + 0.1
        mem_old = np.zeros(size)
        mem_old[0] = float(trial % 3)
        mem_old[size - 2:] = rng.standard_normal(2)
        mem_new = mem_old.copy()
        tol_scale = 1e9 if trial % 5 == 0 else 1e-6
        old.singular_tolerance = new.singular_tolerance = tol_scale
        tau, bem, e, edot, v_des, v_int, rows, damped, gB = old._flat_step(qc, vc, ref, gains, mem_old, D, H)
        conds = []
        for i, r in enumerate(rows):
            conds += [float(abs(r[i]) > 1e-12), 1.0, float(abs(r[N + 1]) > 1e-12), abs(r[N + 1])]
        conds[-1] = gB
        expected = (bem.tolist() + e.tolist() + edot.tolist() + v_des.tolist() + v_int.tolist() + [0.0, 1.0, 0.0] * m
                    + conds + [0.0, 1.0, 0.0, float(damped)])
        tau_new, damped_new, values = new._flat_values(qc, vc, ref, gains, mem_new, D.tolist(), H.tolist())
        assert float(tau[0]) == tau_new and damped == damped_new
        assert values == expected, trial
        assert np.array_equal(mem_old, mem_new)
        damped_seen += damped
    assert damped_seen > 0 and zero_seen > 0


def _controllers(model, scenario):
    gains = scenario.cascade_gains()
    out = []
    for module in (ceic_f7be8a3, sys.modules["eic_drake.controllers.ceic"]):
        out.append(module.CeicController(model, module.CascadeGains(list(gains.a), list(gains.b)), scenario.rate,
                                         order=scenario.order, variant="flat"))
    return out


@pytest.mark.parametrize("case", ["urdf", "damped-model", "urdf-lists"])
def test_lean_flat_controller_is_bit_identical_to_f7be8a3_over_wide_steps_and_gain_changes(case):
    """u, diagnostics and memory equal the f7be8a3 controller's after every step of a wide random walk
    (falling-robot angles, fast velocities), with the gains changed on both contexts twice: the program
    that evaluates the plant (URDF, a model with viscous damping) and the one given ``D, H`` as lists
    (``urdf-lists``, the path of learned models)."""
    scenario = make_scenario("cart3-ceic-tuned")
    model = cart_model(scenario)
    if case == "damped-model":
        model = MultibodyDynamics(model.plant, coordinate_change=np.linalg.inv(model.coordinates.T),
                                  coordinate_names=model.coordinate_names, extra_damping=[0.3, 0.01, 0.02, 0.005])
    old, new = _controllers(model, scenario)
    assert new._lean_flat and new.law._plant_program is not None and (case == "damped-model") == new.law._has_damping
    if case == "urdf-lists":
        new.law._plant_program = None
    c_old, c_new = old.CreateDefaultContext(), new.CreateDefaultContext()
    rng = np.random.default_rng(5)
    N = 4
    x = np.zeros(2 * N)
    ref = np.zeros(3)
    other = CascadeGains([3.0, 40.0, 90.0, 150.0], [4.0, 9.0, 15.0, 22.0])
    for k in range(240):
        if k in (80, 160):
            gains = other if k == 80 else scenario.cascade_gains()
            old.set_gains(c_old, ceic_f7be8a3.CascadeGains(list(gains.a), list(gains.b)))
            new.set_gains(c_new, gains)
        x[:N] = rng.normal(0.0, 0.3, N)
        x[N:] = rng.normal(0.0, 2.0, N)
        ref = ref + rng.normal(0.0, 0.05, 3)
        for system, context in ((old, c_old), (new, c_new)):
            system.GetInputPort("estimated_state").FixValue(context, x)
            system.GetInputPort("reference").FixValue(context, ref)
            system.GetInputPort("estimated_acceleration").FixValue(context, np.zeros(N))
            context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        for group in range(3):
            a = c_old.get_discrete_state(group).value()
            b = c_new.get_discrete_state(group).value()
            assert np.array_equal(a, b), (k, group, a - b)
    assert np.all(np.isfinite(c_new.get_discrete_state(0).value()))
