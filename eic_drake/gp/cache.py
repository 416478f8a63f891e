"""The GP model and data-run cache shared by every GP pipeline (docs/gp.md).

A cached file is named by a :func:`settings_hash` of everything it depends on and kept
under :func:`cache_dir`; files are written atomically (:mod:`eic_drake.io`), and a
corrupted, foreign or stale file is rebuilt and replaced. :func:`cached_or_trained` is the
load-or-train-and-save step of a model (:func:`eic_drake.gp.training.cached_model` for the
Furuta and the leg, ``diagrams/cart3.py`` for the triple cart); :func:`cached_arrays` keeps
a data run's arrays, so models with other training settings reuse the same data.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ModelFileError


def cache_dir() -> Path:
    """Folder of cached models: ``$EIC_DRAKE_CACHE/gp`` or ``~/.cache/eic-drake/gp``."""
    root = os.environ.get("EIC_DRAKE_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "eic-drake") / "gp"


def settings_hash(obj) -> str:
    """A short hash of ``obj`` (JSON with sorted keys; non-JSON values by ``str``).

    Parameters
    ----------
    obj : object
        The settings (dicts, lists, numbers, strings).

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 of the JSON text.
    """
    text = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cache_path(path) -> Path:
    """``path`` itself if absolute, else under :func:`cache_dir`.

    Parameters
    ----------
    path : str or pathlib.Path
        A file name (``<robot>-...-<key>.npz``) or an absolute path.
    """
    path = Path(path)
    return path if path.is_absolute() else cache_dir() / path


def _say(progress: bool, text: str):
    if progress:
        print(f"  {text}", file=sys.stderr, flush=True)


def cached_or_trained(path, key: str, kind, train: Callable, platform: str, nominal: str,
                      progress: bool = False, refresh: bool = False):
    """The model cached at ``path`` if its metadata ``key`` matches, else ``train()`` saved there.

    Parameters
    ----------
    path : str or pathlib.Path
        Cache file; a relative name is under :func:`cache_dir` (:func:`cache_path`).
    key : str
        The model's :func:`settings_hash`; a file with another ``metadata["key"]`` is retrained.
    kind : type
        Model class with ``load(path, platform=..., nominal=...)`` and ``save(path)``
        (:class:`~eic_drake.gp.regression.GpResidual`,
        :class:`~eic_drake.gp.structured.StructuredGp`).
    train : callable
        ``train()`` returns a new model (its ``metadata["key"]`` set to ``key``).
    platform : str
        Robot the model must be for.
    nominal : str
        Nominal model the model must be for.
    progress : bool
        Progress lines on stderr.
    refresh : bool
        Retrain even if a cached model exists.

    Returns
    -------
    object
        The model; an unwritable cache only prints a line (with ``progress``).
    """
    path = cache_path(path)
    if path.is_file() and not refresh:
        try:
            model = kind.load(path, platform=platform, nominal=nominal)
            if model.metadata.get("key") == key:
                _say(progress, f"GP model from cache {path}")
                return model
        except (ModelFileError, OSError, ValueError, KeyError) as exc:
            _say(progress, f"cached GP model unusable ({exc}); retraining")
    model = train()
    try:
        model.save(path)
    except Exception as exc:  # noqa: BLE001 - an unwritable cache must not stop the experiment
        _say(progress, f"could not cache the GP model at {path}: {exc}")
    return model


def cached_arrays(path, collect: Callable, names, progress: bool = False) -> dict:
    """The arrays ``names`` cached at ``path``, else ``collect()`` written there atomically.

    Parameters
    ----------
    path : str or pathlib.Path
        Cache file (``.npz``); a relative name is under :func:`cache_dir` (:func:`cache_path`).
    collect : callable
        ``collect()`` returns a dict holding (at least) the arrays ``names``.
    names : sequence of str
        Arrays kept in the file.
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    dict
        Name -> array.
    """
    from ..io import write_npz

    path = cache_path(path)
    if path.is_file():
        try:
            with np.load(path) as f:
                return {name: f[name] for name in names}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # a corrupted file is collected again
            _say(progress, f"cached data unusable ({exc}); collecting again")
    data = collect()
    arrays = {name: np.asarray(data[name]) for name in names}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_npz(path, arrays)
    except OSError as exc:  # an unwritable cache must not stop the experiment
        _say(progress, f"could not cache the data at {path}: {exc}")
    return arrays
