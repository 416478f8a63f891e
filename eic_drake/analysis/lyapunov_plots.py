"""The two Theorem 1 plots of a :class:`~eic_drake.analysis.lyapunov.LyapunovReport` (docs/bounds.md).

``lyapunov.png``: ``V(t) = eᵀPe`` with its envelope ``max(V(0) e^{−γt}, V_r)`` (paper
Fig. 3e); ``error_phase.png``: the ``‖e_q‖``–``‖ė_q‖`` plane with the ball ``‖e‖ = r``
(paper Fig. 3f). The plot hook :func:`eic_drake.analysis.lyapunov.plot_lyapunov` calls
:func:`plot_report`, which is re-exported from :mod:`eic_drake.analysis.lyapunov`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_report(report, out_dir, title: str = "") -> list:
    """Write the two Theorem 1 plots of a report; return their paths.

    Parameters
    ----------
    report : LyapunovReport
        The report.
    out_dir : str or pathlib.Path
        Existing output folder.
    title : str
        Prefix of the plot titles (the experiment name).
    """
    from ..plotting import _finish, plt

    out_dir = Path(out_dir)
    t = report.t
    paths = []
    td = report.disturbance_time
    after = np.ones_like(t, dtype=bool) if td is None else t >= td

    fig, ax = plt.subplots(figsize=(8, 3.4))
    ax.semilogy(t, np.maximum(report.V, 1e-300), label="V(t) = eᵀPe")
    env = report.envelope()
    if env is not None:
        ax.semilogy(t, report.V[0] * np.exp(-report.gamma * (t - t[0])), "--",
                    label=f"V(0)e^(−γt), γ = {report.gamma:.4g}")
        top = float(report.V.max()) * 10
        positive = report.V[report.V > 0]
        bottom = max(float(positive.min()) / 3, 1e-300) if positive.size else 1e-12
        if report.V_r <= 100 * top:
            ax.axhline(report.V_r, color="k", ls=":", label=f"V_r = λmax(P) r², r = {report.r:.3g}")
            top = max(top, report.V_r * 3)
        else:
            ax.text(0.02, 0.92, f"V_r = λmax(P) r² = {report.V_r:.3g} (above the view), r = {report.r:.3g}",
                    transform=ax.transAxes, fontsize=8)
        ax.set_ylim(bottom, top)
        text = "V ≤ max(V(0)e^(−γt), V_r) " + ("holds" if np.all(report.V <= env * (1 + 1e-9)) else "violated")
    else:
        text = f"no bound: denominator {report.denominator:.3g} ≤ 0"
    if td is not None and len(t) and t[0] <= td <= t[-1]:  # markers only inside the run
        ax.axvline(td, color="r", lw=0.8, alpha=0.6, label="disturbance")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V")
    ax.set_title(f"{title} — Lyapunov function ({text})")
    ax.legend(loc="upper right", fontsize=8)
    paths.append(_finish(fig, out_dir / "lyapunov.png"))

    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    eq, deq = report.eq_norm, report.deq_norm
    ax.plot(eq[~after], deq[~after], "-", lw=0.8, label="before disturbance" if td is not None else None)
    ax.plot(eq[after], deq[after], "--" if td is not None else "-", lw=0.8,
            label="after disturbance" if td is not None else "trajectory")
    xmax, ymax = float(eq.max()) * 1.1, float(deq.max()) * 1.1
    if report.r is not None:
        th = np.linspace(0, np.pi / 2, 200)
        ax.plot(report.r * np.cos(th), report.r * np.sin(th), "k", lw=1.2, label=f"‖e‖ = r = {report.r:.3g}")
        if report.r < 3 * max(xmax, ymax):
            xmax, ymax = max(xmax, report.r * 1.05), max(ymax, report.r * 1.05)
        else:
            ax.text(0.35, 0.92, f"ball radius r = {report.r:.3g} (beyond the view)", transform=ax.transAxes,
                    fontsize=8)
    ax.set_xlim(0, xmax)
    ax.set_ylim(0, ymax)
    ax.set_xlabel("‖e_q‖")
    ax.set_ylabel("‖ė_q‖")
    ax.set_title(f"{title} — error phase plane")
    ax.legend(loc="lower right", fontsize=8)
    paths.append(_finish(fig, out_dir / "error_phase.png"))
    return paths
