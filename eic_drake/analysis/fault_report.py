"""The fault table of :mod:`eic_drake.analysis.faults` as Markdown and JSON (``eic-drake faults``)."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..experiment import check_output_dir
from ..scenario import Scenario, robot_name, to_dict

# FaultOutcome and ImpactThreshold (eic_drake.analysis.faults, which imports this module)
# appear in annotations only, as names.

#: An impact is "recovered" when |e_u| = |q_u − q_u^e| stays below this (rad) afterwards.
SETTLE_THRESHOLD = 0.05


def _num(value, fmt="{:.4g}") -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and not np.isfinite(value):
        return "nan"
    return fmt.format(value)


def table_rows(outcomes: Sequence[FaultOutcome]) -> tuple:
    """``(headers, rows)`` of the fault table (strings).

    Parameters
    ----------
    outcomes : sequence of FaultOutcome
        The rows.
    """
    coords = []
    for o in outcomes:
        for k in o.errors:
            if k not in coords:
                coords.append(k)
    headers = (["scenario", "setting", "status", "failed at (s)", "why"] + [f"mean |e| {c}" for c in coords]
               + ["peak |q_u| (rad)", "settle (s)", "max |u| (saturated)", "log complete"])
    rows = []
    for o in outcomes:
        why = o.reason.split(":")[0].split(" (")[0] if o.status != "ok" else "-"
        rows.append([o.fault, o.setting, o.status, _num(o.diverged_at, "{:.3f}"), why]
                    + [_num(o.errors.get(c)) for c in coords]
                    + [_num(o.peak_unactuated, "{:.3f}"), _num(o.settle_s, "{:.2f}"),
                       f"{o.max_abs_u:.3g} {o.input_unit} ({100 * o.saturated_fraction:.1f} %)",
                       "yes" if o.log_complete else "NO"])
    return headers, rows


def format_markdown(name: str, base: Scenario, outcomes: Sequence[FaultOutcome],
                    threshold: Optional[ImpactThreshold] = None, command: Optional[str] = None) -> str:
    """The fault table as Markdown (with the command that regenerates it).

    Parameters
    ----------
    name : str
        Experiment name.
    base : Scenario
        The scenario every fault started from.
    outcomes : sequence of FaultOutcome
        The rows.
    threshold : ImpactThreshold, optional
        Adds the impact-threshold line.
    command : str, optional
        The command that regenerates the table (default: ``eic-drake faults NAME`` with
        the duration and seed).
    """
    headers, rows = table_rows(outcomes)
    command = command or f"eic-drake faults {name} --duration {base.duration:g} --seed {base.seed}"

    def cells(values):
        return "| " + " | ".join(str(v).replace("|", "\\|") for v in values) + " |"

    lines = [f"# Fault table: {name}", "",
             f"{base.duration:g} s runs, seed {base.seed}, gap `{base.gap}`, robot `{robot_name(base.robot)}`. "
             f"Regenerate: `{command}`.", "",
             cells(headers), "|" + "|".join("---" for _ in headers) + "|"]
    lines += [cells(r) for r in rows]
    if threshold is not None:
        lines += ["", f"Impact threshold: {threshold.summary()}."]
    lines += ["", "Status `ok`: balanced to the end; `diverged`: stopped at the time given "
                  "(balance lost or non-finite state). Errors: mean \\|e\\| after the steady window "
                  f"({base.steady_window:g} s), actuated against the reference, unactuated against the BEM. "
                  f"Settle: time after the impact until \\|q_u − q_u^e\\| stays below {SETTLE_THRESHOLD} rad."]
    return "\n".join(lines) + "\n"


def write_report(name: str, base: Scenario, outcomes: Sequence[FaultOutcome], out_dir,
                 threshold: Optional[ImpactThreshold] = None, command: Optional[str] = None) -> list:
    """Write ``faults.md`` and ``faults.json`` into ``out_dir``; return the paths.

    Parameters
    ----------
    name : str
        Experiment name.
    base : Scenario
        The scenario every fault started from.
    outcomes : sequence of FaultOutcome
        The rows.
    out_dir : str or pathlib.Path
        Output folder (created).
    threshold : ImpactThreshold, optional
        Included in both files.
    command : str, optional
        The regenerating command (see :func:`format_markdown`).
    """
    from ..io import write_bytes, write_json

    path = check_output_dir(out_dir)
    md = write_bytes(path / "faults.md", format_markdown(name, base, outcomes, threshold, command).encode())
    data = {"experiment": name, "duration": base.duration, "seed": base.seed, "command": command,
            "scenario": to_dict(base), "faults": [o.as_dict() for o in outcomes],
            "impact_threshold": threshold.as_dict() if threshold is not None else None}
    js = write_json(path / "faults.json", data)  # atomic (docs/errors.md#output-folders)
    return [md, js]
