"""What a run leaves in its ``--out`` folder: only this run's files (docs/robots.md#export)."""

from pathlib import Path

#: Files a run writes into its ``--out`` folder (the only ones :func:`remove_stale_outputs` removes).
OUTPUT_PATTERNS = ("*.png", "log.npz", "metrics.json", "log.csv", "animation.html")


def remove_stale_outputs(out_dir, written) -> list:
    """Delete output files (:data:`OUTPUT_PATTERNS`) in ``out_dir`` that this run did not write.

    A reused ``--out`` folder then holds only this run's results; other files are kept.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The run's output folder.
    written : iterable of path
        Files the run wrote.

    Returns
    -------
    list of pathlib.Path
        The files removed.
    """
    path = Path(out_dir)
    keep = {Path(p).resolve() for p in written}
    removed = []
    for pattern in OUTPUT_PATTERNS:
        for f in path.glob(pattern):
            if f.is_file() and f.resolve() not in keep:
                f.unlink()
                removed.append(f)
    return removed
