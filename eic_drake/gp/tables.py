"""Paper 000's Tables 1 and 2 reproduced in simulation (``eic-drake reproduce table1|table2``).

Every row runs with the ``hardware`` reality gap (SPEC.md 5, 7) and the same seed, so
all rows control the same simulated robot. Table 1 (Furuta): EIC on the GP-corrected
``S^n1`` and ``S^n2``, a discrete LQR tracking baseline (``furuta-lqr``) in place of the
paper's GP-MPC column, and EIC on the physical model. Table 2 (3-link leg): PEIC and NEIC
(α = 0.5, 1, 1.5) on the GP-corrected nominal model, PEIC and NEIC (α = 1) on the physical
model, and two extra rows (not in the paper) with the GP on top of the URDF's own model
(``nominal=physical``: the GP learns the reality gap alone). Errors are mean ± std of ``|e|`` over the steady window (from 5 s), as
``metrics.json``; a row that loses balance is reported as diverged, with its errors up to
then. ``∫uᵀu dt`` is in the input's units (V² s for the Furuta, N² m² s for the leg; SPEC.md
11: the paper's 5.8 is not comparable).

Outputs (:func:`reproduce`): ``table.md``, ``table.json``, one figure like the paper's Fig. 3
(Furuta: arm and pendulum angles, tracking error, the adapted gains around the 17 s
impact) or Fig. 4 (leg: motion and errors under PEIC and NEIC), and each row's
``log.npz`` / ``metrics.json`` in a sub-folder.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from ..experiment import check_output_dir, run_experiment, save_result

#: Paper values (hardware), SPEC.md 7: coordinate -> (mean, std) in rad, plus effort.
PAPER_TABLE1 = {
    "S^n1 (GP)": {"theta1": (0.024, 0.017), "theta2": (0.009, 0.005)},
    "S^n2 (GP)": {"theta1": (0.096, 0.034), "theta2": (0.009, 0.039)},
    "LQR (baseline; paper: GP-MPC)": {"theta1": (0.087, 0.052), "theta2": (0.007, 0.006)},
    "physical-model EIC": {"theta1": (0.109, 0.040), "theta2": (0.026, 0.015)},
}

PAPER_TABLE2 = {
    "PEIC (GP)": {"theta1": (0.0302, 0.0178), "theta2": (0.0566, 0.0685), "theta3": (0.1182, 0.0160),
                  "norm": (0.1343, 0.0166), "effort": 5.7659},
    "NEIC (GP, α = 0.5)": {"theta1": (0.1395, 0.0946), "theta2": (0.1166, 0.0512), "theta3": (0.0303, 0.0209),
                           "norm": (0.2001, 0.0770), "effort": 5.9022},
    "NEIC (GP, α = 1.0)": {"theta1": (0.0651, 0.0416), "theta2": (0.0756, 0.0481), "theta3": (0.0195, 0.0152),
                           "norm": (0.1101, 0.0499), "effort": 5.7089},
    "NEIC (GP, α = 1.5)": {"theta1": (0.0376, 0.0302), "theta2": (0.0792, 0.0482), "theta3": (0.0207, 0.0169),
                           "norm": (0.0972, 0.0470), "effort": 5.7305},
    "PEIC (model)": {"theta1": (0.2168, 0.1165), "theta2": (0.2398, 0.1649), "theta3": (0.0179, 0.0140),
                     "norm": (0.3587, 0.1307), "effort": 5.7978},
    "NEIC (model, α = 1)": {"theta1": (0.1374, 0.0922), "theta2": (0.1237, 0.0597), "theta3": (0.0455, 0.0385),
                            "norm": (0.2095, 0.0769), "effort": 5.8452},
}


def table_rows(table: str):
    """``[(label, experiment, overrides)]`` of a table.

    Parameters
    ----------
    table : {"table1", "table2"}
        Paper 000's Table 1 (Furuta) or Table 2 (3-link).
    """
    hw = {"gap": "hardware"}
    if table == "table1":
        return [("S^n1 (GP)", "furuta-eic-gp", dict(hw, nominal="n1")),
                ("S^n2 (GP)", "furuta-eic-gp", dict(hw, nominal="n2")),
                ("LQR (baseline; paper: GP-MPC)", "furuta-lqr", dict(hw)),
                ("physical-model EIC", "furuta-eic", dict(hw))]
    if table == "table2":
        return [("PEIC (GP)", "leg3-peic-gp", dict(hw)),
                ("NEIC (GP, α = 0.5)", "leg3-neic-gp", dict(hw, alpha=0.5)),
                ("NEIC (GP, α = 1.0)", "leg3-neic-gp", dict(hw, alpha=1.0)),
                ("NEIC (GP, α = 1.5)", "leg3-neic-gp", dict(hw, alpha=1.5)),
                ("PEIC (model)", "leg3-peic", dict(hw)),
                ("NEIC (model, α = 1)", "leg3-neic", dict(hw, alpha=1.0)),
                ("extra: PEIC (GP on the physical model)", "leg3-peic-gp", dict(hw, nominal="physical")),
                ("extra: NEIC (GP on the physical model, α = 0.5)", "leg3-neic-gp",
                 dict(hw, nominal="physical", alpha=0.5)),
                ("extra: NEIC (GP on the physical model, α = 1)", "leg3-neic-gp",
                 dict(hw, nominal="physical", alpha=1.0)),
                ("extra: NEIC (GP on the physical model, α = 1.5)", "leg3-neic-gp",
                 dict(hw, nominal="physical", alpha=1.5))]
    from ..errors import ConfigurationError

    raise ConfigurationError(f"unknown table '{table}': use table1 or table2")


def _coords(table: str):
    return ["theta1", "theta2"] if table == "table1" else ["theta1", "theta2", "theta3_abs"]


def row_summary(label: str, experiment: str, overrides: dict, result) -> dict:
    """The JSON record of one row.

    Parameters
    ----------
    label : str
        Row label (as in the paper).
    experiment : str
        Experiment name.
    overrides : dict
        The row's scenario overrides.
    result : RunResult
        The row's run.
    """
    m = result.metrics
    out = {"row": label, "experiment": experiment, "overrides": overrides, "status": m["status"],
           "diverged_at": m["diverged_at"], "reason": m.get("reason", ""),
           "errors": m["errors"], "error_norm": m["error_norm"], "effort": m["effort"],
           "input_unit": m["input_unit"], "wall_s": m["wall_s"], "realtime_factor": m["realtime_factor"],
           "controller_step_us": m.get("controller_step_us")}
    d = result.arrays
    if "gp_variance" in d:
        names = [str(x) for x in d["diagnostics_names"]]
        t = d["t"]
        gains = {}
        for nm in names:
            if "_hat[" in nm:
                col = d["diagnostics"][:, names.index(nm)]
                gains[nm] = {"median": float(np.median(col)), "max": float(np.max(col))}
                after = (t >= 17.0) & (t <= 20.0)
                if after.any():
                    gains[nm]["max_17_20s"] = float(np.max(col[after]))
                    before = (t >= 5.0) & (t < 17.0)
                    gains[nm]["median_5_17s"] = float(np.median(col[before])) if before.any() else None
        out["adapted_gains"] = gains
        out["variance_max"] = np.max(d["gp_variance_raw"], axis=0).tolist()
    return out


def _fmt(stats, scale=1.0):
    if stats is None or stats.get("mean") is None:
        return "–"
    return f"{stats['mean'] * scale:.4f} ± {stats['std'] * scale:.4f}"


def markdown(table: str, rows: list, duration: float, seed: int) -> str:
    """The table as Markdown (ours beside the paper's).

    Parameters
    ----------
    table : {"table1", "table2"}
        Paper 000's Table 1 (Furuta) or Table 2 (3-link).
    rows : list of dict
        Row records (:func:`row_summary`).
    duration : float
        Simulated seconds per row.
    seed : int
        Seed of every row.
    """
    coords = _coords(table)
    lines = []
    if table == "table1":
        lines.append(f"Table 1 (Furuta), `hardware` gap, seed {seed}, {duration:g} s runs; errors in rad "
                     "(paper values ×0.1 rad converted to rad), mean ± std over t ≥ 5 s.")
        lines.append("")
        lines.append("| row | status | \\|e1\\| ours | \\|e1\\| paper | \\|e2\\| ours | \\|e2\\| paper | ∫uᵀu dt ours |")
        lines.append("|---|---|---|---|---|---|---|")
        for r in rows:
            p = PAPER_TABLE1.get(r["row"], {})
            lines.append("| {} | {} | {} | {} | {} | {} | {:.4g} {}² s |".format(
                r["row"], _status(r), _fmt(r["errors"].get("theta1")), _paper(p.get("theta1")),
                _fmt(r["errors"].get("theta2")), _paper(p.get("theta2")), r["effort"], r["input_unit"]))
    else:
        lines.append(f"Table 2 (3-link leg), `hardware` gap, seed {seed}, {duration:g} s runs; errors in rad, "
                     "mean ± std over t ≥ 5 s (e3: absolute link-3 angle against the BEM).")
        lines.append("")
        lines.append("| row | status | \\|e1\\| ours / paper | \\|e2\\| ours / paper | \\|e3\\| ours / paper | "
                     "‖e‖ ours / paper | ∫uᵀu dt ours (paper) |")
        lines.append("|---|---|---|---|---|---|---|")
        for r in rows:
            p = PAPER_TABLE2.get(r["row"], {})
            cells = [f"{_fmt(r['errors'].get(c))} / {_paper(p.get(k))}"
                     for c, k in zip(coords, ("theta1", "theta2", "theta3"))]
            lines.append("| {} | {} | {} | {} | {} | {} / {} | {:.4g} N²m² s ({}) |".format(
                r["row"], _status(r), *cells, _fmt(r["error_norm"]), _paper(p.get("norm")), r["effort"],
                p.get("effort", "–")))
    lines.append("")
    lines.append("Regenerate: `eic-drake reproduce " + table + f" --duration {duration:g} --seed {seed}`.")
    return "\n".join(lines) + "\n"


def _paper(v):
    return "–" if v is None else f"{v[0]:.4f} ± {v[1]:.4f}"


def _status(r):
    return "ok" if r["status"] == "ok" else f"diverged at {r['diverged_at']:.2f} s"


def reproduce(table: str, out_dir, duration: float = 30.0, seed: int = 0, progress: bool = True) -> dict:
    """Run every row of a table, write ``table.md``, ``table.json``, the figure and row logs.

    Parameters
    ----------
    table : {"table1", "table2"}
        Paper 000's Table 1 (Furuta) or Table 2 (3-link).
    out_dir : str or pathlib.Path
        Output folder (created).
    duration : float
        Simulated seconds per row.
    seed : int
        Seed of every row (the same simulated robot).
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    dict
        ``{"table", "duration", "seed", "rows": [...], "markdown", "files"}``.
    """
    out = check_output_dir(out_dir)
    specs = table_rows(table)
    rows, results = [], []
    start = time.perf_counter()
    for k, (label, exp, over) in enumerate(specs):
        if progress:
            print(f"[{k + 1}/{len(specs)}] {label}: {exp} " + " ".join(f"{a}={b}" for a, b in over.items())
                  + f"  ({time.perf_counter() - start:.0f} s elapsed)", file=sys.stderr, flush=True)
        result = run_experiment(exp, over, duration=duration, seed=seed)
        sub = out / _slug(label)
        save_result(result, sub, plots=False)
        rows.append(row_summary(label, exp, over, result))
        results.append((label, result))
        if progress:
            r = rows[-1]
            errs = ", ".join(f"|e| {c} {_fmt(r['errors'].get(c))}" for c in _coords(table))
            print(f"      {_status(r)}; {errs}; effort {r['effort']:.4g}; wall {r['wall_s']:.1f} s",
                  file=sys.stderr, flush=True)
    md = markdown(table, rows, duration, seed)
    (out / "table.md").write_text(md)
    record = {"table": table, "duration": duration, "seed": seed, "rows": rows,
              "paper": PAPER_TABLE1 if table == "table1" else PAPER_TABLE2}
    with open(out / "table.json", "w") as f:
        json.dump(record, f, indent=2, default=_json_default)
    fig = figure(table, results, out)
    record["markdown"] = md
    record["files"] = [str(out / "table.md"), str(out / "table.json"), str(fig)]
    return record


def _slug(label: str) -> str:
    keep = "".join(ch if ch.isalnum() else "_" for ch in label.lower())
    return "_".join(p for p in keep.split("_") if p)


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(type(obj))


def figure(table: str, results: list, out: Path) -> Path:
    """``fig3.png`` (Table 1) or ``fig4.png`` (Table 2), after the paper's figures.

    Parameters
    ----------
    table : {"table1", "table2"}
        Paper 000's Table 1 (Furuta) or Table 2 (3-link).
    results : list of (str, RunResult)
        ``(label, result)`` of each row, in row order.
    out : pathlib.Path
        Output folder.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if table == "table1":
        fig, ax = plt.subplots(2, 2, figsize=(12, 7.5))
        for label, r in results:
            d = r.arrays
            t = d["t"]
            ax[0, 0].plot(t, d["q_ctrl"][:, 0], lw=0.8, label=label)
            ax[0, 1].plot(t, d["q_ctrl"][:, 1], lw=0.8, label=label)
            ax[1, 0].plot(t, d["q_ctrl"][:, 0] - d["q_ref"][:, 0], lw=0.8, label=label)
        d0 = results[0][1].arrays
        ax[0, 0].plot(d0["t"], d0["q_ref"][:, 0], "k--", lw=1.0, label="θ1^d")
        ax[0, 1].plot(d0["t"], d0["q_bem"][:, 0], "k--", lw=0.6, label="BEM (S^n1)")
        ax[0, 0].set_title("(a) arm angle θ1 (rad)")
        ax[0, 1].set_title("(b) pendulum angle θ2 (rad)")
        ax[1, 0].set_title("(c) tracking error θ1 − θ1^d (rad)")
        names = [str(x) for x in d0["diagnostics_names"]]
        if "kp2_hat[theta2]" in names:
            t0 = d0["t"]
            keep = t0 > 0  # the first logged sample precedes the first control update
            a = ax[1, 1]
            for key, style in (("kp1_hat[theta1]", "-"), ("kd1_hat[theta1]", "--")):
                a.plot(t0[keep], d0["diagnostics"][keep, names.index(key)], style, lw=0.9, label=key.split("[")[0])
            a.set_ylabel("k̂_p1, k̂_d1")
            b = a.twinx()
            for key, style in (("kp2_hat[theta2]", "-"), ("kd2_hat[theta2]", "--")):
                b.plot(t0[keep], d0["diagnostics"][keep, names.index(key)], style, color="tab:red", lw=0.8,
                       label=key.split("[")[0])
            b.set_ylabel("k̂_p2, k̂_d2", color="tab:red")
            a.axvline(17.0, color="gray", ls=":")
            a.legend(fontsize=7, loc="upper left")
            b.legend(fontsize=7, loc="upper right")
            a.set_title(f"(d) variance-adapted gains ({results[0][0]}), impact at 17 s")
        for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
            a.axvline(17.0, color="gray", ls=":")
            a.legend(fontsize=7)
        for a in ax.ravel():
            a.set_xlabel("t (s)")
        path = out / "fig3.png"
    else:
        fig, ax = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
        wanted = ("PEIC (GP)", "NEIC (GP, α = 1.0)")
        picks = [(label, r) for label, r in results if label in wanted] or results[:2]
        for col, (label, r) in enumerate(picks[:2]):
            d = r.arrays
            t = d["t"]
            for i, nm in enumerate(("θ1", "θ2")):
                ax[0, col].plot(t, d["q_ctrl"][:, i], lw=0.8, label=nm)
                ax[0, col].plot(t, d["q_ref"][:, i], "--", lw=0.8, label=nm + "^d")
            ax[1, col].plot(t, d["q_ctrl"][:, 2], lw=0.8, label="θ2 + θ3 (absolute link 3)")
            ax[1, col].plot(t, d["q_bem"][:, 0], "--", lw=0.8, label="BEM")
            for i, nm in enumerate(("e1", "e2")):
                ax[2, col].plot(t, d["q_ctrl"][:, i] - d["q_ref"][:, i], lw=0.8, label=nm)
            ax[2, col].plot(t, d["q_ctrl"][:, 2] - d["q_bem"][:, 0], lw=0.8, label="e3")
            status = r.metrics["status"] + ("" if r.metrics["diverged_at"] is None
                                            else f" at {r.metrics['diverged_at']:.2f} s")
            ax[0, col].set_title(f"{label}: actuated joints ({status})")
            ax[1, col].set_title(f"{label}: link 3 and its BEM")
            ax[2, col].set_title(f"{label}: tracking errors")
            for a in ax[:, col]:
                a.legend(fontsize=7)
        for a in ax[-1]:
            a.set_xlabel("t (s)")
        path = out / "fig4.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
