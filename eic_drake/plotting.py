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
        ax.set_ylabel("rad" if "x" != names[i] else "m")
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(title + " — tracking")
    axes[-1, 0].set_xlabel("t (s)")
    paths.append(_finish(fig, out_dir / "tracking.png"))

    m = d["q_bem"].shape[1]
    fig, axes = plt.subplots(m, 1, figsize=(8, 2.4 * m), sharex=True, squeeze=False)
    for j in range(m):
        ax = axes[j, 0]
        ax.plot(t, d["q_ctrl"][:, n + j], label=names[n + j])
        ax.plot(t, d["q_bem"][:, j], "--", label=f"BEM {names[n + j]}")
        ax.set_ylabel("rad")
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(title + " — balance")
    axes[-1, 0].set_xlabel("t (s)")
    paths.append(_finish(fig, out_dir / "bem.png"))

    if d["null_space"].shape[1]:
        fig, ax = plt.subplots(figsize=(8, 2.8))
        ax.plot(t, d["null_space"])
        ax.set_ylabel("V_nᵀ e_a (rad)")
        ax.set_xlabel("t (s)")
        ax.set_title(title + " — null-space coordinate of the tracking error (Lemma 1)")
        paths.append(_finish(fig, out_dir / "null_space.png"))

    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.plot(t, d["u"])
    ax.set_ylabel(f"u ({result.input_unit})")
    ax.set_xlabel("t (s)")
    ax.set_title(title + " — applied input")
    paths.append(_finish(fig, out_dir / "input.png"))
    return paths
