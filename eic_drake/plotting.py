"""Plots of a run (matplotlib, saved as PNG; no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _finish(fig, path: Path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _push_marker(axes, result, t):
    """A vertical line at the push, only when it falls inside the run."""
    d = getattr(result.scenario, "disturbance", None)
    if d is None or not len(t) or not (t[0] <= d.time <= t[-1]):
        return
    for ax in np.ravel(axes):
        ax.axvline(d.time, color="r", lw=0.8, alpha=0.5)


def _smooth(t, x, window: float = 0.1):
    """Centred moving mean of ``x`` over ``window`` seconds (NaN-safe)."""
    x = np.asarray(x, float)
    if len(t) < 3:
        return x
    k = max(1, int(round(window / max(float(np.median(np.diff(t))), 1e-12))))
    ok = np.isfinite(x)
    num = np.convolve(np.where(ok, x, 0.0), np.ones(k), "same")
    den = np.convolve(ok.astype(float), np.ones(k), "same")
    return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def plot_run(result, out_dir: Path) -> list:
    """Write ``tracking.png``, ``bem.png``, ``null_space.png`` (n > m) and ``input.png``.

    Parameters
    ----------
    result : RunResult
        The run (:func:`~eic_drake.experiment.run_experiment`).
    out_dir : str or pathlib.Path
        Existing output folder.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out_dir = Path(out_dir)
    d = result.arrays
    t = d["t"]
    names = list(d["coordinate_names"])
    units = [str(x) for x in d["coordinate_units"]] if "coordinate_units" in d else ["rad"] * len(names)
    n = int(np.sum(d["actuated"]))
    paths = []
    title = f"{result.name}: {result.metrics['status']}"
    if result.metrics.get("diverged_at") is not None:
        title += f" at {result.metrics['diverged_at']:.2f} s"

    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i, 0]
        ax.plot(t, d["q_ctrl"][:, i], label=f"{names[i]}")
        ax.plot(t, d["q_ref"][:, i], "--", label=f"{names[i]} reference")
        ax.set_ylabel(f"{names[i]} ({units[i]})")
        ax.legend(loc="upper right", fontsize=8)
    _push_marker(axes, result, t)
    axes[0, 0].set_title(title + " — tracking")
    axes[-1, 0].set_xlabel("t (s)")
    paths.append(_finish(fig, out_dir / "tracking.png"))

    m = d["q_bem"].shape[1]
    fig, axes = plt.subplots(m, 2, figsize=(11, 2.4 * m), sharex=True, squeeze=False)
    tb = t[1:]  # the first sample is logged before the first BEM solve
    for j in range(m):
        ax, ex = axes[j, 0], axes[j, 1]
        bem = d["q_bem"][1:, j]
        q = d["q_ctrl"][1:, n + j]
        ax.plot(tb, bem, color="0.6", lw=0.6, alpha=0.5, label=f"BEM {names[n + j]} (raw)")
        ax.plot(tb, _smooth(tb, bem), "--", color="C1", label=f"BEM {names[n + j]} (0.1 s mean)")
        ax.plot(tb, q, color="C0", label=names[n + j])
        ax.set_ylabel(f"{names[n + j]} ({units[n + j]})")
        ax.legend(loc="upper right", fontsize=8)
        ex.plot(tb, q - bem, color="0.6", lw=0.6, alpha=0.5, label="raw")
        ex.plot(tb, _smooth(tb, q - bem), color="C3", label="0.1 s mean")
        ex.set_ylabel(f"{names[n + j]} − BEM ({units[n + j]})")
        ex.legend(loc="upper right", fontsize=8)
    _push_marker(axes, result, t)
    axes[0, 0].set_title(title + " — balance")
    axes[0, 1].set_title("balance error")
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    paths.append(_finish(fig, out_dir / "bem.png"))

    if d["null_space"].shape[1]:
        fig, ax = plt.subplots(figsize=(8, 2.8))
        ax.plot(t, d["null_space"])
        ax.set_ylabel("V_nᵀ e_a (rad)")
        ax.set_xlabel("t (s)")
        ax.set_title(title + " — null-space coordinate of the tracking error (Lemma 1)")
        paths.append(_finish(fig, out_dir / "null_space.png"))

    fig, ax = plt.subplots(figsize=(8, 2.8))
    joints = [str(nm) for nm, a in zip(d["joint_names"], d["actuated"]) if a]
    for k in range(d["u"].shape[1]):
        ax.plot(t, d["u"][:, k], label=f"u {joints[k] if k < len(joints) else k}")
    if d["u"].shape[1] > 1:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_ylabel(f"u ({result.input_unit})")
    ax.set_xlabel("t (s)")
    ax.set_title(title + " — applied input")
    paths.append(_finish(fig, out_dir / "input.png"))
    return paths
