"""The figure of a seeded table (``reproduce``): each row's per-seed error, falls marked.

One panel per reported coordinate; a row is a line of points, one per seed (the run's mean
``|e|`` from the steady window), with the mean across balanced seeds as a bar and the
paper's hardware value as a diamond where it has one. A seed that fell is an ``×`` at the
top of the panel, labelled with the time it fell. See docs/gp.md#results.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import atomic_write


def plot_table(table: str, rows: list, paper: dict, path) -> Path:
    """Write the per-seed figure of a table to ``path`` (PNG, atomically).

    Parameters
    ----------
    table : str
        Table name (``table1``, ``table2``, ``ceic-gp``), for the title.
    rows : list of dict
        Rows of :func:`eic_drake.gp.tables.summarize_row`.
    paper : dict
        ``{row label: {coordinate: (mean, std)}}`` of the paper (may be empty).
    path : str or pathlib.Path
        The PNG file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    coords = list(rows[0]["coords"]) if rows else []
    fig = Figure(figsize=(4.2 * max(1, len(coords)), 0.45 * len(rows) + 1.8))
    axes = fig.subplots(1, max(1, len(coords)), squeeze=False, sharey=True)
    labels = [r["row"] for r in rows]
    for j, coord in enumerate(coords):
        ax = axes[0, j]
        top = 0.0
        for i, r in enumerate(rows):
            vals = [p["errors"].get(coord) for p in r["per_seed"] if p["balanced"]]
            vals = [v for v in vals if v is not None and np.isfinite(v)]
            top = max([top] + vals)
            ref = (paper.get(r["row"]) or {}).get(coord)
            if ref is not None:
                top = max(top, ref[0])
        top = 1.15 * top if top > 0 else 1.0
        for i, r in enumerate(rows):
            y = len(rows) - 1 - i
            vals = [p["errors"].get(coord) for p in r["per_seed"] if p["balanced"]]
            vals = [v for v in vals if v is not None and np.isfinite(v)]
            ax.plot(vals, [y] * len(vals), "o", color="C0", ms=5, alpha=0.8,
                    label="seed (balanced)" if i == 0 and j == 0 else None)
            if vals:
                ax.plot([np.mean(vals)] * 2, [y - 0.3, y + 0.3], "-", color="C0", lw=2,
                        label="mean over balanced seeds" if j == 0 and i == 0 else None)
            fell = [p for p in r["per_seed"] if not p["balanced"]]
            for k, p in enumerate(fell):
                ax.plot(top * (0.97 - 0.04 * k), y, "x", color="C3", ms=7,
                        label="fell" if j == 0 and not any(not q["balanced"] for rr in rows[:i]
                                                          for q in rr["per_seed"]) and k == 0 else None)
            ref = (paper.get(r["row"]) or {}).get(coord)
            if ref is not None:
                ax.plot(ref[0], y, "D", color="C2", ms=5, label="paper (hardware)" if j == 0 and i == 0 else None)
        ax.set_xlim(0, top)
        ax.set_title(f"|e| {coord}")
        ax.set_xlabel("mean |e| from 5 s (rad, m for x)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_yticks(range(len(rows)))
    axes[0, 0].set_yticklabels(list(reversed(labels)))
    handles, names = [], []
    for ax in axes[0]:
        h, n = ax.get_legend_handles_labels()
        for hh, nn in zip(h, n):
            if nn not in names:
                handles.append(hh)
                names.append(nn)
    if handles:
        fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
    seeds = sorted({p["seed"] for r in rows for p in r["per_seed"]})
    fig.suptitle(f"{table}: per-seed errors, hardware gap, seeds {seeds[0]}–{seeds[-1]}" if seeds else table)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=110))
