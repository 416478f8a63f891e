"""GP-enhanced EIC on the Furuta pendulum under the ``hardware`` reality gap (issue 4).

One GP model (``S^n1``, the literal formulation, trained here on 30 s of data from the same simulated robot, 300
points, in a temporary cache) and two 12 s runs with the impact moved to 8 s:

- the GP-corrected model beats the physical-model EIC on mean ``|e1|`` before the impact
  (measured: 0.022 vs 0.038 rad over 3–7.9 s; the 30 s Table 1 row: 0.040 vs 0.075);
- after the impact the variance-adapted gains rise above their pre-impact level (logged in
  the controller diagnostics, ``k̂_p1`` up to its bound) and the pendulum recovers.
"""

import numpy as np
import pytest

from eic_drake.experiment import run_experiment

#: End-to-end runs: deselected by `pytest -m "not slow"`, run by CI.
pytestmark = pytest.mark.slow

IMPACT = {"time": 8.0, "impulse": 0.05, "duration": 0.05}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("EIC_DRAKE_CACHE", str(tmp_path_factory.mktemp("gp_cache")))
    try:
        gp = run_experiment("furuta-eic-gp", {"gap": "hardware", "nominal": "n1", "disturbance": IMPACT,
                                              "gp_formulation": "literal",
                                              "data_duration": 30.0, "points": 300}, duration=12.0, seed=0)
    finally:
        mp.undo()
    physical = run_experiment("furuta-eic", {"gap": "hardware", "disturbance": IMPACT}, duration=12.0, seed=0)
    return gp, physical


def _window(result, t0, t1, column):
    a = result.arrays
    t = a["t"]
    m = (t >= t0) & (t < t1)
    if column == 0:
        return np.abs(a["q_ctrl"][m, 0] - a["q_ref"][m, 0])
    return np.abs(a["q_ctrl"][m, 1] - a["q_bem"][m, 0])


def test_gp_with_sn1_beats_physical_model_on_e1(runs):
    gp, physical = runs
    assert gp.metrics["status"] == "ok" and physical.metrics["status"] == "ok"
    e1_gp = _window(gp, 3.0, 7.9, 0).mean()
    e1_phys = _window(physical, 3.0, 7.9, 0).mean()
    assert e1_gp < 0.8 * e1_phys, (e1_gp, e1_phys)
    # The run logs what the GP block fed the gains.
    assert gp.arrays["gp_variance"].shape == gp.arrays["gp_mean"].shape == (len(gp.arrays["t"]), 2)


def test_adaptive_gains_rise_after_impact_and_pendulum_recovers(runs):
    gp, _ = runs
    a = gp.arrays
    t = a["t"]
    names = [str(x) for x in a["diagnostics_names"]]
    before = (t >= 3.0) & (t < 8.0)
    after = (t >= 8.0) & (t < 10.0)
    for key, rise in (("kp1_hat[theta1]", 2.0), ("kd1_hat[theta1]", 0.5)):
        col = a["diagnostics"][:, names.index(key)]
        assert col[after].max() > np.median(col[before]) + rise, key
    # S^n1's pendulum channel is switched off (it does not beat the nominal row on held-out
    # data), so its normalised variance is 0 and k̂_p2 stays at 1000 (docs/gp.md#variance).
    assert not gp.setup.loop.controller.model.residual.active[1]
    assert np.all(a["diagnostics"][1:, names.index("kp2_hat[theta2]")] == 1000.0)  # [0]: before the first sample
    # The pushed pendulum swings (> 0.2 rad) and is back near its BEM within 3 s.
    assert np.abs(a["q_ctrl"][t > 8.0, 1]).max() > 0.2
    assert _window(gp, 11.0, 12.1, 1).mean() < 0.03
    assert gp.metrics["status"] == "ok"
