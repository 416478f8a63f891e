"""Tests of eic_drake.analysis.linearize beyond the platforms' own (test_ceic, test_generic):
the learned Coulomb feature in the analysed loop (docs/gp.md#analysis)."""

import numpy as np
import pytest

from eic_drake.analysis.linearize import analysis_scenario, analyze_experiment, without_learned_coulomb
from eic_drake.experiment import get_experiment
from eic_drake.gp.instrumental import PhysicalBasis

GP_HARDWARE = {"nominal": "n2", "gap": "hardware", "kn": [0.0, 0.0, 0.0, 0.0], "gp_formulation": "structured-iv"}


def _parametric(setup):
    residual = setup.loop.controller.model.residual
    return getattr(residual, "gp", residual).parametric


@pytest.mark.slow
def test_without_learned_coulomb_zeroes_only_the_coulomb_coefficients():
    setup = get_experiment("furuta-eic-gp").build(analysis_scenario("furuta-eic-gp", GP_HARDWARE, seed=0))
    before = _parametric(setup)
    kept = [b.copy() for b in before.beta]
    assert without_learned_coulomb(setup)
    after = _parametric(setup)
    k = PhysicalBasis.FEATURES.index("coulomb")
    assert after is not before and all(np.array_equal(b, c) for b, c in zip(before.beta, kept))  # a copy
    for c, (b0, b1) in enumerate(zip(kept, after.beta)):
        j = len(before.basis.columns[c]) + k
        assert b1[j] == 0.0 and np.array_equal(np.delete(b0, j), np.delete(b1, j))
    assert np.any([b0[len(before.basis.columns[c]) + k] != 0 for c, b0 in enumerate(kept)])  # it had one
    # the loop without a learned model has nothing to remove
    plain = get_experiment("furuta-eic").build(analysis_scenario("furuta-eic", {"gap": "hardware"}, seed=0))
    assert not without_learned_coulomb(plain)


@pytest.mark.slow
def test_the_learned_coulomb_feature_alone_is_what_linearises_unstable():
    """With the plant's Coulomb friction off, the model's tanh(q̇/v_s) compensation is a negative
    damping; without it the GP loop's slow pair is the physical model's (docs/gp.md#analysis)."""
    physical = analyze_experiment("furuta-eic", {"gap": "hardware"}, seed=0)
    off = analyze_experiment("furuta-eic-gp", GP_HARDWARE, seed=0)
    on = analyze_experiment("furuta-eic-gp", GP_HARDWARE, seed=0, learned_coulomb=True)
    assert off["learned_coulomb_removed"] and not on["learned_coulomb_removed"]
    assert off["stable"] and physical["stable"]
    assert abs(off["max_real_part"] - physical["max_real_part"]) < 0.5
    assert on["max_real_part"] > off["max_real_part"] + 1.0
