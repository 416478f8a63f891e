"""Atomic, consistent output files (see docs/errors.md#output-folders).

Rules every command follows:

- a file is written to a temporary name in its own folder, flushed to disk and renamed
  (``os.replace``), so a reader sees the old file or the new one, never half of one;
- a run's files are staged together in a hidden folder (``.staging-*``) inside the output
  folder and renamed into place at the end, the manifest (``metrics.json``) last; the
  manifest names every file of the run with its size and sha256 (:func:`verify_folder`
  tells a complete run from a broken or stale one);
- the files of an earlier run in the same folder are removed before a new run starts
  (:func:`clear_previous_run`): only the names that run's manifest lists (and the fixed
  names of a run), never other files;
- on ``ENOSPC`` the partial files are removed and :class:`~eic_drake.errors.DiskFullError`
  ("disk full") is raised; the command line prints it on one line and exits 1.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterable, Optional

import numpy as np

from .errors import DiskFullError

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Key of the manifest (``metrics.json``, ``montecarlo.json``) naming the run's files.
FILES_KEY = "files"

#: Names a run writes whatever its manifest says (removed with an earlier run).
RUN_FILES = ("log.npz", "metrics.json")


def _open(path, mode: str = "wb"):
    """Open a file for writing (one place, so tests can make the disk fill at a chosen byte).

    Parameters
    ----------
    path : path
        File to open.
    mode : str
        ``wb`` or ``ab``.
    """
    return open(path, mode)


def _disk_full(path, exc: OSError) -> DiskFullError:
    return DiskFullError(f"disk full: could not write '{path}' ({exc.strerror or exc}); partial files removed")


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def json_text(data) -> str:
    """Indented JSON of ``data`` (NumPy scalars and arrays, paths converted).

    Parameters
    ----------
    data : object
        JSON-serialisable data.
    """
    return json.dumps(data, indent=2, default=_json_default)


def json_line(data) -> str:
    """Compact one-line JSON of ``data`` (a ``records.jsonl`` line).

    Parameters
    ----------
    data : object
        JSON-serialisable data.
    """
    return json.dumps(data, default=_json_default, separators=(",", ":"))


def atomic_write(path, write: Callable) -> Path:
    """Write ``path`` through ``write(file)`` to a temporary name beside it, then rename.

    Parameters
    ----------
    path : str or pathlib.Path
        Final file name (its folder must exist).
    write : callable
        ``write(binary_file)`` writes the content.

    Returns
    -------
    pathlib.Path
        ``path``. On any exception the temporary file is removed (``ENOSPC`` becomes
        :class:`~eic_drake.errors.DiskFullError`) and the old ``path`` is left as it was.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # as open() would create it, not mkstemp's 0600
    try:
        with _open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            raise _disk_full(path, exc) from None
        raise
    return path


def write_bytes(path, data: bytes) -> Path:
    """Atomically write ``data`` to ``path``.

    Parameters
    ----------
    path : path
        Final file name.
    data : bytes
        Content.
    """
    return atomic_write(path, lambda f: f.write(data))


def write_json(path, data) -> Path:
    """Atomically write ``data`` as indented JSON.

    Parameters
    ----------
    path : path
        Final file name.
    data : object
        JSON-serialisable data (NumPy values converted).
    """
    return write_bytes(path, json_text(data).encode())


def write_npz(path, arrays: dict, compressed: bool = True) -> Path:
    """Atomically write ``arrays`` as an ``.npz`` file (no temporary ``.tmp.npz`` left behind).

    Parameters
    ----------
    path : path
        Final file name (kept as given, even without ``.npz``).
    arrays : dict
        Name -> array.
    compressed : bool
        ``np.savez_compressed`` (default) or ``np.savez``.
    """
    save = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda f: save(f, **arrays))


def append_line(path, line: str):
    """Append one line to ``path`` and flush it to disk (a record log such as ``records.jsonl``).

    On ``ENOSPC`` the file is cut back to its previous length (no partial line) and
    :class:`~eic_drake.errors.DiskFullError` is raised.

    Parameters
    ----------
    path : path
        The file (created if missing).
    line : str
        One line without its newline.
    """
    path = Path(path)
    size = path.stat().st_size if path.exists() else 0
    try:
        with _open(path, "ab") as f:
            f.write((line + "\n").encode())
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.truncate(path, size)
        if exc.errno == errno.ENOSPC:
            raise _disk_full(path, exc) from None
        raise


def read_lines(path) -> list:
    """The complete JSON lines of a record log (a truncated last line is dropped and cut off).

    Parameters
    ----------
    path : path
        A file written by :func:`append_line`.
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    records, good = [], 0
    for raw in data.split(b"\n"):
        end = good + len(raw) + 1
        if end > len(data):  # no newline: a line cut by an interrupt or a full disk
            break
        try:
            records.append(json.loads(raw))
        except (ValueError, UnicodeDecodeError):
            break
        good = end
    if good < len(data):
        os.truncate(path, good)
    return records


def sha256_of(path) -> str:
    """Hex sha256 of a file.

    Parameters
    ----------
    path : path
        The file.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _safe_name(name) -> bool:
    return isinstance(name, str) and name and "/" not in name and "\\" not in name and name not in (".", "..")


def clear_previous_run(folder, manifest: str = "metrics.json", names: Iterable[str] = RUN_FILES) -> list:
    """Remove the files of an earlier run in ``folder`` (before a new run writes there).

    Removed: the names listed in the earlier manifest's ``files``, the fixed ``names``,
    and leftover staging folders and temporary files of an interrupted write. Other
    files are never touched.

    Parameters
    ----------
    folder : path
        The output folder.
    manifest : str
        Manifest file name of that kind of run.
    names : iterable of str
        Fixed file names of that kind of run.

    Returns
    -------
    list of pathlib.Path
        The removed paths.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    targets = set(names) | {manifest}
    try:
        listed = json.loads((folder / manifest).read_text()).get(FILES_KEY, {})
        targets |= {n for n in listed if _safe_name(n)}
    except (OSError, ValueError, AttributeError):
        pass
    removed = []
    for entry in folder.iterdir():
        stale = entry.name.startswith(".staging-") or (entry.name.startswith(".") and entry.name.endswith(".tmp"))
        if entry.name in targets or stale:
            if entry.is_dir() and not entry.is_symlink():
                if stale:
                    shutil.rmtree(entry, ignore_errors=True)
                    removed.append(entry)
                continue
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
                removed.append(entry)
    return removed


class StagedRun:
    """Stage a run's files in a hidden folder of ``folder``; :meth:`commit` renames them into place.

    Use as a context manager: leaving it without :meth:`commit` (an exception, an
    interrupt, a full disk) removes the staged files, and nothing of the run appears.

    Parameters
    ----------
    folder : path
        The output folder (exists).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.folder))
        self.names: list = []

    def __enter__(self) -> "StagedRun":
        return self

    def __exit__(self, exc_type, exc, tb):
        shutil.rmtree(self.staging, ignore_errors=True)
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            raise _disk_full(getattr(exc, "filename", None) or self.folder, exc) from None
        return False

    def path(self, name: str) -> Path:
        """Staged path of file ``name`` (write there; it is renamed into place by :meth:`commit`).

        Parameters
        ----------
        name : str
            File name (no folders).
        """
        if name not in self.names:
            self.names.append(name)
        return self.staging / name

    def write_npz(self, name: str, arrays: dict):
        """Stage an ``.npz`` file.

        Parameters
        ----------
        name : str
            File name.
        arrays : dict
            Name -> array.
        """
        write_npz(self.path(name), arrays)

    def adopt(self, paths) -> list:
        """Register files a writer put into :attr:`staging` (e.g. plots); return their final paths.

        Parameters
        ----------
        paths : iterable of path
            Files inside :attr:`staging`.
        """
        out = []
        for p in paths:
            p = Path(p)
            if p.parent.resolve() != self.staging.resolve():
                continue
            self.path(p.name)
            out.append(self.folder / p.name)
        return out

    def commit(self, manifest: str, data: dict, existing=()) -> list:
        """Write the manifest (``data`` plus ``files``: name -> bytes, sha256) and rename all into place.

        Parameters
        ----------
        manifest : str
            Manifest file name (``metrics.json``), written last.
        data : dict
            Manifest content (a ``files`` key is added to a copy).
        existing : iterable of str
            Files already in place in the folder (e.g. ``records.jsonl``) also listed.

        Returns
        -------
        list of pathlib.Path
            Final paths, the manifest last.
        """
        files = {}
        for name in self.names:
            p = self.staging / name
            if p.is_file():
                files[name] = {"bytes": p.stat().st_size, "sha256": sha256_of(p)}
        for name in existing:
            p = self.folder / name
            if p.is_file():
                files[name] = {"bytes": p.stat().st_size, "sha256": sha256_of(p)}
        content = dict(data)
        content[FILES_KEY] = files
        write_json(self.staging / manifest, content)
        out = []
        for name in self.names:
            if name not in files:
                continue
            os.replace(self.staging / name, self.folder / name)
            out.append(self.folder / name)
        os.replace(self.staging / manifest, self.folder / manifest)
        out.append(self.folder / manifest)
        return out


def verify_folder(folder, manifest: str = "metrics.json") -> list:
    """Problems of an output folder: manifest missing or unreadable, a listed file missing or changed.

    Parameters
    ----------
    folder : path
        An output folder.
    manifest : str
        Its manifest.

    Returns
    -------
    list of str
        Empty for a complete, consistent run.
    """
    folder = Path(folder)
    try:
        data = json.loads((folder / manifest).read_text())
    except FileNotFoundError:
        return [f"{manifest} missing"]
    except (OSError, ValueError) as exc:
        return [f"{manifest} unreadable: {exc}"]
    problems = []
    for name, info in (data.get(FILES_KEY) or {}).items():
        p = folder / name
        if not p.is_file():
            problems.append(f"{name} missing")
        elif p.stat().st_size != info.get("bytes") or sha256_of(p) != info.get("sha256"):
            problems.append(f"{name} does not match its checksum")
    if FILES_KEY not in data:
        problems.append(f"{manifest} names no files")
    return problems


def stage_dir_of(folder) -> Optional[Path]:
    """The first leftover staging folder in ``folder`` (``None`` if clean).

    Parameters
    ----------
    folder : path
        An output folder.
    """
    for entry in Path(folder).glob(".staging-*"):
        return entry
    return None
