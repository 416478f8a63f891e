"""Verb ``export``: a run folder's ``log.npz`` as one tidy CSV (docs/robots.md#export).

Columns ``time, signal, joint, value, unit``: one row per sample, signal and joint, so a
spreadsheet or a data-frame library reads a run without this package.
"""

import csv
import json
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError

#: Signals exported: key of ``log.npz`` -> (names key, which names, unit suffix).
SIGNALS = (
    ("q", "joint_names", "all", ""),
    ("v", "joint_names", "all", "/s"),
    ("q_ctrl", "coordinate_names", "all", ""),
    ("q_ref", "coordinate_names", "actuated", ""),
    ("v_ref", "coordinate_names", "actuated", "/s"),
    ("q_bem", "coordinate_names", "unactuated", ""),
    ("q_est", "joint_names", "all", ""),
    ("v_est", "joint_names", "all", "/s"),
)


def register(sub):
    p = sub.add_parser("export", help="write a run's log.npz as one tidy CSV (time, signal, joint, value, unit)")
    p.add_argument("run", metavar="RUN", help="run folder (holding log.npz and metrics.json)")
    p.add_argument("--csv", nargs="?", const="", default=None, metavar="PATH",
                   help="write CSV (default RUN/log.csv)")
    p.set_defaults(func=cmd_export)


def tidy_rows(arrays: dict, input_unit: str):
    """Yield ``(time, signal, joint, value, unit)`` rows of a run's arrays.

    Parameters
    ----------
    arrays : mapping
        ``log.npz`` content (``t``, the signals, their name and unit arrays).
    input_unit : str
        Unit of ``u`` (``metrics.json``'s ``input_unit``).
    """
    t = np.asarray(arrays["t"])
    joints = [str(x) for x in arrays["joint_names"]]
    coords = [str(x) for x in arrays["coordinate_names"]]
    n = int(np.sum(arrays["actuated"]))
    junits = [str(x) for x in arrays["joint_units"]] if "joint_units" in arrays else ["rad"] * len(joints)
    cunits = [str(x) for x in arrays["coordinate_units"]] if "coordinate_units" in arrays else ["rad"] * len(coords)
    actuated_joints = [j for j, a in zip(joints, arrays["actuated"]) if a]
    table = []
    for key, names_key, part, suffix in SIGNALS:
        if key not in arrays:
            continue
        names, units = (joints, junits) if names_key == "joint_names" else (coords, cunits)
        sel = {"all": slice(None), "actuated": slice(0, n), "unactuated": slice(n, None)}[part]
        table.append((key, names[sel], [u + suffix for u in units[sel]], np.asarray(arrays[key])))
    table.append(("u", actuated_joints, [input_unit] * len(actuated_joints), np.asarray(arrays["u"])))
    for k, time in enumerate(t):
        for key, names, units, data in table:
            for j, (name, unit) in enumerate(zip(names, units)):
                if j < data.shape[1]:
                    yield float(time), key, name, float(data[k, j]), unit


def export_csv(run_dir, path=None) -> Path:
    """Write ``run_dir/log.npz`` as a tidy CSV; return its path.

    Parameters
    ----------
    run_dir : str or pathlib.Path
        Folder of a run (``eic-drake run --out``).
    path : str or pathlib.Path, optional
        CSV file (default ``run_dir/log.csv``).
    """
    run = Path(run_dir)
    log = run / "log.npz"
    if not log.is_file():
        raise ConfigurationError(f"export: {log} not found (give the folder of a run)")
    metrics = run / "metrics.json"
    unit = json.loads(metrics.read_text()).get("input_unit", "") if metrics.is_file() else ""
    out = Path(path) if path else run / "log.csv"
    with np.load(log) as arrays, open(out, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time", "signal", "joint", "value", "unit"])
        for row in tidy_rows(dict(arrays), unit):
            writer.writerow([f"{row[0]:.6g}", row[1], row[2], f"{row[3]:.9g}", row[4]])
    return out


def cmd_export(args):
    if args.csv is None:
        raise ConfigurationError("export needs a format: --csv [PATH]")
    out = export_csv(args.run, args.csv or None)
    print(f"wrote {out}")
    return 0
