"""Paper 000's Tables 1 and 2 and the cart's GP rows over seeds (``eic-drake reproduce``).

Every row runs with the ``hardware`` reality gap on ``--seeds`` seeds (default 5): seed
``s`` draws the gap's parameter errors, the sensor noise *and* the GP's training data (the
data run and the subset draw use the scenario seed; the training cache is keyed by it), so
row ``r`` on seed ``s`` and row ``r'`` on seed ``s`` control the same simulated robot. The
runs go through :func:`eic_drake.analysis.montecarlo.run_monte_carlo` (one executor for
the whole table, ``--workers``, default 2). Reported per row: mean ± std *across seeds*
of each run's mean ``|e|`` (over t ≥ 5 s, balanced runs only), the balanced count, and for
GP rows a paired comparison with their physical-model row: on how many seeds the GP run
balanced and has the smaller mean ``|e1|`` (and ``‖e‖``) than the physical run on the same
seed (a seed where only the physical run falls counts for the GP; where the GP falls,
against it). See docs/gp.md#results. Table 1 (Furuta): EIC on the GP-corrected ``S^n1`` and
``S^n2`` (structured formulation, converted nominal models), ``S^n2`` as printed with the
literal formulation, a discrete LQR in place of the paper's GP-MPC column, and EIC on the
physical model. Table 2 (3-link leg): PEIC and NEIC (α = 0.5, 1, 1.5) on the GP-corrected
converted nominal model, PEIC and NEIC (α = 1) with the GP on the physical model, and the
physical-model rows. ``ceic-gp``: the flat cascade on the triple cart with and without the
GP. ``∫uᵀu dt`` is not tabulated (the paper's 5.8 is not comparable).

Outputs (:func:`reproduce`): ``table.md`` (rows, paired comparisons, per-seed values, wall
time), ``table.json`` (every record) and ``table.png`` (per-seed errors, falls marked;
:func:`eic_drake.gp.table_plot.plot_table`), each written atomically.
"""

from __future__ import annotations

import sys
import time
from typing import Optional

import numpy as np

from ..experiment import check_output_dir
from ..io import json_text, write_bytes
from .table_plot import plot_table

#: Paper values (hardware), docs/findings.md#paper-results: coordinate -> (mean, std) in rad, plus effort.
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



#: Paired physical-model row of each GP row (paired comparison).
#: Per-run error windows split at the push (``metrics.json`` keys, docs/gp.md#push-window).
WINDOWS = ("errors_before_impact", "errors_after_impact")


PAIRS = {
    "table1": {"S^n1 (GP)": "physical-model EIC", "S^n2 (GP)": "physical-model EIC",
               "S^n2 (GP, paper k_n)": "physical-model EIC", "S^n1 (GP, paper k_n)": "physical-model EIC",
               "S^n1 (GP, structured)": "physical-model EIC",
               "S^n2 (GP, structured)": "physical-model EIC",
               "S^n1 (GP, literal)": "physical-model EIC", "S^n2 (GP, literal)": "physical-model EIC"},
    "table2": {"PEIC (GP)": "PEIC (model)", "NEIC (GP, α = 0.5)": "NEIC (model, α = 0.5)",
               "NEIC (GP, α = 1.0)": "NEIC (model, α = 1)", "NEIC (GP, α = 1.5)": "NEIC (model, α = 1.5)",
               "PEIC (GP on the physical model)": "PEIC (model)",
               "NEIC (GP on the physical model, α = 1)": "NEIC (model, α = 1)",
               "NEIC (GP on the physical model, α = 0.5)": "NEIC (model, α = 0.5)",
               "NEIC (GP on the physical model, α = 1.5)": "NEIC (model, α = 1.5)"},
    "ceic-gp": {"flat CEIC (GP on the physical model)": "flat CEIC (physical model)",
                "flat CEIC (identified model)": "flat CEIC (physical model)"},
}

TABLES = ("table1", "table2", "ceic-gp")


def table_rows(table: str):
    """``[(label, experiment, overrides)]`` of a table.

    Parameters
    ----------
    table : {"table1", "table2", "ceic-gp"}
        Paper 000's Table 1 (Furuta), Table 2 (3-link) or the triple cart's GP rows.
    """
    hw = {"gap": "hardware"}
    if table == "table1":
        # structured-iv (the default formulation) with k_n = 0: on the data the variance-adaptive
        # gains only add noise, after the 17 s push they raise the balance gains into the input
        # limit (docs/gp.md#tables-over-seeds); the paper's k_n are row 6. The structured rows
        # keep k_n1 = k_n2 = 0: their tracking-gain variance terms lose the BEM's root after the push.
        iv, kn0 = {"gp_formulation": "structured-iv"}, {"kn": [0.0, 0.0, 0.0, 0.0]}
        kn = {"kn": [0.0, 0.0, 500.0, 200.0]}
        st = {"gp_formulation": "structured"}
        return [("S^n1 (GP)", "furuta-eic-gp", dict(hw, nominal="n1", **iv, **kn0)),
                ("S^n2 (GP)", "furuta-eic-gp", dict(hw, nominal="n2", **iv, **kn0)),
                ("S^n2 (GP, literal)", "furuta-eic-gp", dict(hw, nominal="n2-literal", gp_formulation="literal", **kn)),
                ("LQR (baseline; paper: GP-MPC)", "furuta-lqr", dict(hw)),
                ("physical-model EIC", "furuta-eic", dict(hw)),
                ("S^n2 (GP, paper k_n)", "furuta-eic-gp", dict(hw, nominal="n2", kn=[50.0, 10.0, 500.0, 200.0], **iv)),
                ("S^n1 (GP, structured)", "furuta-eic-gp", dict(hw, nominal="n1", **st, **kn)),
                ("S^n2 (GP, structured)", "furuta-eic-gp", dict(hw, nominal="n2", **st, **kn)),
                ("S^n1 (GP, paper k_n)", "furuta-eic-gp", dict(hw, nominal="n1", kn=[50.0, 10.0, 500.0, 200.0], **iv))]
    if table == "table2":
        # GP rows: k_n = 0 (docs/gp.md#tables-over-seeds); rows 1-4 structured-iv on the converted
        # paper nominal; 5, 6, 11, 12 inertial-iv on the physical model (the URDF's body
        # parameters identified, actuated rows corrected; docs/gp.md#inertial-basis).
        iv = {"gp_formulation": "structured-iv", "kn": [0.0, 0.0, 0.0, 0.0]}
        phys = dict(hw, nominal="physical", gp_channels="actuated", gp_formulation="inertial-iv", kn=[0.0, 0.0, 0.0, 0.0])
        return [("PEIC (GP)", "leg3-peic-gp", dict(hw, **iv)),
                ("NEIC (GP, α = 0.5)", "leg3-neic-gp", dict(hw, alpha=0.5, **iv)),
                ("NEIC (GP, α = 1.0)", "leg3-neic-gp", dict(hw, alpha=1.0, **iv)),
                ("NEIC (GP, α = 1.5)", "leg3-neic-gp", dict(hw, alpha=1.5, **iv)),
                ("PEIC (GP on the physical model)", "leg3-peic-gp", dict(phys)),
                ("NEIC (GP on the physical model, α = 1)", "leg3-neic-gp", dict(phys, alpha=1.0)),
                ("PEIC (model)", "leg3-peic", dict(hw)),
                ("NEIC (model, α = 0.5)", "leg3-neic", dict(hw, alpha=0.5)),
                ("NEIC (model, α = 1)", "leg3-neic", dict(hw, alpha=1.0)),
                ("NEIC (model, α = 1.5)", "leg3-neic", dict(hw, alpha=1.5)),
                ("NEIC (GP on the physical model, α = 0.5)", "leg3-neic-gp", dict(phys, alpha=0.5)),
                ("NEIC (GP on the physical model, α = 1.5)", "leg3-neic-gp", dict(phys, alpha=1.5))]
    if table == "ceic-gp":
        # Row 1: the cascade on the robot identified from the data runs (gp_formulation
        # inertial, the default; docs/gp.md#triple-cart-reproduce-ceic-gp); row 3: a GP on
        # [q, q̇] over the URDF (the previous formulation).
        return [("flat CEIC (GP on the physical model)", "cart3-ceic-gp", dict(hw, gp_formulation="plain")),
                ("flat CEIC (physical model)", "cart3-ceic-tuned", dict(hw)),
                ("flat CEIC (identified model)", "cart3-ceic-id", dict(hw))]
    from ..errors import ConfigurationError

    raise ConfigurationError(f"unknown table '{table}': use one of {', '.join(TABLES)}")


def _coords(table: str):
    if table == "table1":
        return ["theta1", "theta2"]
    if table == "table2":
        return ["theta1", "theta2", "theta3_abs"]
    if table == "ceic-gp":  # the tracked coordinate e_r = x first: the paired comparison is on it
        return ["x", "theta1", "theta2_abs", "theta3_abs"]
    return None


def seed_variation(scenario, index: int, seed: int, rng, box: dict, joints: list) -> dict:
    """Variation of a table run: the seed alone (same initial state on every seed).

    Parameters
    ----------
    scenario : Scenario
        The row's scenario.
    index, seed : int
        Run index and its seed.
    rng : numpy.random.Generator
        Unused (the seed draws everything).
    box : dict
        Unused.
    joints : list of str
        Unused.
    """
    return {"seed": int(seed)}


def _stats(values):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return None
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0, "n": int(v.size)}


def summarize_row(label: str, experiment: str, overrides: dict, records: list, coords) -> dict:
    """One row over seeds: per-seed records, balanced count, mean ± std across seeds.

    Parameters
    ----------
    label, experiment : str
        Row label and experiment.
    overrides : dict
        The row's overrides.
    records : list of dict
        Monte Carlo records (:func:`eic_drake.analysis.montecarlo.run_one`), one per seed.
    coords : list of str or None
        Coordinates reported (None: all in the records).
    """
    per_seed = []
    for r in sorted(records, key=lambda r: r["seed"]):
        per_seed.append({"seed": int(r["seed"]), "balanced": bool(r["balanced"]), "status": r["status"],
                         "diverged_at": r.get("diverged_at"), "errors": dict(r.get("errors") or {}),
                         "error_norm": r.get("error_norm"), "wall_s": r.get("wall_s"), "error": r.get("error")})
        for key in WINDOWS:
            if r.get(key):
                per_seed[-1][key] = dict(r[key])
    if coords is None:
        coords = sorted({c for p in per_seed for c in p["errors"]})
    bal = [p for p in per_seed if p["balanced"]]
    row = {"row": label, "experiment": experiment, "overrides": overrides, "seeds": [p["seed"] for p in per_seed],
           "balanced": len(bal), "runs": len(per_seed), "per_seed": per_seed, "coords": list(coords),
           "errors": {c: _stats([p["errors"].get(c) for p in bal]) for c in coords},
           "error_norm": _stats([p["error_norm"] for p in bal])}
    for key in WINDOWS:  # the push windows, in the same form as ``errors``
        if any(p.get(key) for p in per_seed):
            row[key] = {c: _stats([(p.get(key) or {}).get(c) for p in bal]) for c in coords}
    return row


def paired(gp_row: dict, physical_row: dict, coord: str, window: Optional[str] = None) -> dict:
    """Paired comparison on the same seeds: GP better when it balanced and has the smaller
    mean error (or the physical run fell).

    Parameters
    ----------
    gp_row, physical_row : dict
        Rows of :func:`summarize_row`.
    coord : str
        Coordinate, or ``"norm"`` for ``‖e‖``.
    window : str, optional
        One of :data:`WINDOWS`: compare the errors of that window instead of the whole
        steady window (seeds without it are left out).

    Returns
    -------
    dict
        ``better`` (seeds), ``of`` (common seeds), ``fraction``, ``per_seed`` ({seed: bool}),
        ``mean_change`` (relative change of the mean over seeds where both balanced).
    """
    def value(p):
        if window is not None:
            return (p.get(window) or {}).get(coord)
        return p["error_norm"] if coord == "norm" else p["errors"].get(coord)

    phys = {p["seed"]: p for p in physical_row["per_seed"]}
    verdict, ratios = {}, []
    for p in gp_row["per_seed"]:
        q = phys.get(p["seed"])
        if q is None or (window is not None and p["balanced"] and q["balanced"]
                         and (value(p) is None or value(q) is None)):
            continue
        if not p["balanced"]:
            verdict[p["seed"]] = False
        elif not q["balanced"]:
            verdict[p["seed"]] = True
        else:
            verdict[p["seed"]] = bool(value(p) < value(q))
            ratios.append(value(p) / value(q) - 1.0)
    n = len(verdict)
    better = int(sum(verdict.values()))
    return {"better": better, "of": n, "fraction": better / n if n else None, "per_seed": verdict,
            "mean_change": float(np.mean(ratios)) if ratios else None}


def _fmt(stats, scale=1.0):
    if stats is None or stats.get("mean") is None:
        return "–"
    return f"{stats['mean'] * scale:.4f} ± {stats['std'] * scale:.4f}"


def _paper(v):
    return "–" if v is None else f"{v[0]:.4f} ± {v[1]:.4f}"


def markdown(table: str, rows: list, duration: float, seeds: list, wall_s: float,
             row_numbers: Optional[list] = None) -> str:
    """The table as Markdown: rows over seeds beside the paper's, paired comparisons, per-seed values.

    Parameters
    ----------
    table : {"table1", "table2", "ceic-gp"}
        The table.
    rows : list of dict
        Rows of :func:`summarize_row` (with ``paired`` for GP rows).
    duration : float
        Simulated seconds per run.
    seeds : list of int
        The seeds.
    wall_s : float
        Wall time of the table (s).
    row_numbers : list of int, optional
        The ``--rows`` the table was run with (quoted in its regenerate command).
    """
    paper = PAPER_TABLE1 if table == "table1" else PAPER_TABLE2 if table == "table2" else {}
    coords = rows[0]["coords"] if rows else []
    keys = {"theta3_abs": "theta3"}
    lines = [f"{table}: `hardware` gap, seeds {seeds[0]}–{seeds[-1]} ({len(seeds)}), {duration:g} s runs; "
             "mean ± std across seeds of each run's mean |e| (t ≥ 5 s, balanced runs), rad (m for x)", ""]
    head = "| row | balanced | " + " | ".join(f"\\|e\\| {c} (paper)" for c in coords) +         " | ‖e‖ | GP better on \\|e1\\| | GP better on ‖e‖ |"
    lines += [head, "|" + "---|" * (len(coords) + 5)]
    for r in rows:
        p = paper.get(r["row"], {})
        cells = [f"{_fmt(r['errors'].get(c))} ({_paper(p.get(keys.get(c, c)))})" for c in coords]
        pe, pn = r.get("paired_e1"), r.get("paired_norm")
        pair = [f"{x['better']}/{x['of']}" + (f" ({100 * x['mean_change']:+.0f} %)" if x["mean_change"] is not None
                                             else "") if x else "–" for x in (pe, pn)]
        lines.append(f"| {r['row']} | {r['balanced']}/{r['runs']} | " + " | ".join(cells)
                     + f" | {_fmt(r['error_norm'])} | {pair[0]} | {pair[1]} |")
    lines += ["", "Per seed (mean |e| of the first coordinate; F = fell at t s):", "",
              "| row | " + " | ".join(f"seed {s}" for s in seeds) + " |", "|" + "---|" * (len(seeds) + 1)]
    for r in rows:
        by = {p["seed"]: p for p in r["per_seed"]}
        cells = []
        for s in seeds:
            p = by.get(s)
            if p is None:
                cells.append("–")
            elif p["status"] == "failed":
                cells.append("error")
            elif not p["balanced"]:
                cells.append(f"F {p['diverged_at']:.2f}")
            else:
                cells.append(f"{p['errors'].get(coords[0], float('nan')):.4f}")
        lines.append(f"| {r['row']} | " + " | ".join(cells) + " |")
    lines += _window_lines(rows)
    lines += paired_verdicts(rows, coords[0] if coords else None)
    only = f" --rows {','.join(str(int(r)) for r in row_numbers)}" if row_numbers else ""
    lines += ["", f"Wall time {wall_s:.0f} s. Regenerate: `eic-drake reproduce {table} --seeds {len(seeds)} "
              f"--seed {seeds[0]} --duration {duration:g}{only}`."]
    return "\n".join(lines) + "\n"


def paired_verdicts(rows: list, coord) -> list:
    """Markdown lines: per GP row and seed, the paired verdict and its reason (who fell when).

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`summarize_row`; those with ``paired_e1`` (and ``paired_with``) are listed.
    coord : str or None
        The first coordinate (its per-seed mean ``|e|`` is quoted).
    """
    by_label = {r["row"]: r for r in rows}
    out = []
    for r in rows:
        pe, partner = r.get("paired_e1"), by_label.get(r.get("paired_with"))
        if not pe or partner is None:
            continue
        if not out:
            out += ["", "Paired verdicts (GP row against its physical-model row, same seed):", ""]
        phys = {p["seed"]: p for p in partner["per_seed"]}
        cells = []
        for p in r["per_seed"]:
            q = phys.get(p["seed"])
            if q is None:
                continue
            # a table read back from table.json has its seed keys as strings
            better = pe["per_seed"].get(p["seed"], pe["per_seed"].get(str(p["seed"])))
            if not p["balanced"]:
                why = f"GP falls at {p['diverged_at']:.2f} s" if p.get("diverged_at") is not None else "GP failed"
            elif not q["balanced"]:
                why = f"physical falls at {q['diverged_at']:.2f} s, GP balances" \
                    if q.get("diverged_at") is not None else "physical failed, GP balances"
            else:
                why = f"{p['errors'].get(coord, float('nan')):.4f} against {q['errors'].get(coord, float('nan')):.4f}"
            cells.append(f"seed {p['seed']}: {'GP better' if better else 'GP not better'} ({why})")
        out.append(f"- {r['row']}: " + "; ".join(cells))
    return out


def _window_lines(rows: list) -> list:
    """Markdown of the push windows: mean ± std across seeds before / after the push, paired change."""
    if not any(r.get(WINDOWS[0]) for r in rows):
        return []
    c = rows[0]["coords"][0]
    lines = ["", f"Before and after the push (mean |e| of {c}: t ≥ 5 s before the push; from the push to the end):", "",
             "| row | before the push | GP better before | after the push | GP better after |", "|---|---|---|---|---|"]
    for r in rows:
        cells = []
        for w in WINDOWS:
            pw = r.get(f"paired_{w}")
            pair = "–" if not pw else f"{pw['better']}/{pw['of']}" + (
                f" ({100 * pw['mean_change']:+.0f} %)" if pw["mean_change"] is not None else "")
            cells += [_fmt((r.get(w) or {}).get(c)), pair]
        lines.append(f"| {r['row']} | " + " | ".join(cells) + " |")
    return lines


def reproduce(table: str, out_dir, duration: float = 30.0, seed: int = 0, progress: bool = True, seeds: int = 5,
              workers: int = 2, executor=None, rows: Optional[list] = None) -> dict:
    """Run every row of a table on ``seeds`` seeds; write ``table.md`` and ``table.json``.

    Parameters
    ----------
    table : {"table1", "table2", "ceic-gp"}
        The table.
    out_dir : str or pathlib.Path
        Output folder (created).
    duration : float
        Simulated seconds per run.
    seed : int
        First seed (the seeds are ``seed … seed + seeds − 1``).
    progress : bool
        Progress lines on stderr.
    seeds : int
        Number of seeds.
    workers : int
        Worker processes of the Monte Carlo executor (ignored with ``executor``).
    executor : concurrent.futures.Executor, optional
        Where the runs go (default: a process pool of ``workers``, shared by all rows).
    rows : list of int, optional
        1-based indices of the rows to run (default all). ``table.md`` and ``table.json``
        are rewritten after every row, so an interrupted table keeps its finished rows.

    Returns
    -------
    dict
        ``{"table", "duration", "seeds", "rows", "markdown", "files", "wall_s"}``.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from ..analysis.montecarlo import run_monte_carlo
    from ..errors import ConfigurationError

    if not (isinstance(seeds, int) and seeds >= 1):
        raise ConfigurationError(f"--seeds must be a positive integer, got {seeds!r}")
    out = check_output_dir(out_dir)
    specs = table_rows(table)
    if rows:
        bad = [r for r in rows if not (1 <= int(r) <= len(specs))]
        if bad:
            raise ConfigurationError(f"--rows: {table} has rows 1..{len(specs)}, got {bad}")
        specs = [specs[int(r) - 1] for r in rows]
    seed_list = list(range(int(seed), int(seed) + int(seeds)))
    own = executor is None
    if own:
        executor = ProcessPoolExecutor(max_workers=int(workers), mp_context=multiprocessing.get_context("spawn"))
    start = time.perf_counter()
    done = []
    record = None
    try:
        for k, (label, exp, over) in enumerate(specs):
            row_start = time.perf_counter()
            if progress:
                print(f"[{k + 1}/{len(specs)}] {label}: {exp} " + " ".join(f"{a}={b}" for a, b in over.items())
                      + f"  ({time.perf_counter() - start:.0f} s elapsed)", file=sys.stderr, flush=True)
            mc = run_monte_carlo(exp, seeds, executor=executor, overrides=over, duration=duration, base_seed=seed,
                                 variation=seed_variation, progress=progress)
            done.append(summarize_row(label, exp, over, mc.records, _coords(table)))
            done[-1]["wall_s"] = time.perf_counter() - row_start
            record = _write(table, out, done, duration, seed_list, time.perf_counter() - start, rows)
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    record["files"] = [str(out / "table.md"), str(out / "table.json"), str(out / "table.png")]
    return record


def _write(table, out, rows, duration, seed_list, wall, row_numbers=None):
    """Pair the rows, write ``table.md`` and ``table.json``; return the record."""
    by_label = {r["row"]: r for r in rows}
    for r in rows:
        partner = PAIRS.get(table, {}).get(r["row"])
        if partner in by_label:
            r["paired_with"] = partner
            r["paired_e1"] = paired(r, by_label[partner], r["coords"][0])
            r["paired_norm"] = paired(r, by_label[partner], "norm")
            for w in WINDOWS:
                if r.get(w):
                    r[f"paired_{w}"] = paired(r, by_label[partner], r["coords"][0], window=w)
    md = markdown(table, rows, duration, seed_list, wall, row_numbers)
    paper = PAPER_TABLE1 if table == "table1" else PAPER_TABLE2 if table == "table2" else {}
    record = {"table": table, "duration": duration, "seeds": seed_list, "rows": rows, "wall_s": wall,
              "paper": paper}
    write_bytes(out / "table.md", md.encode())
    write_bytes(out / "table.json", json_text(record).encode())
    plot_table(table, rows, paper, out / "table.png")
    record["markdown"] = md
    return record

