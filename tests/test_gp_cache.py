"""The shared GP cache (eic_drake.gp.cache): hash, load-or-train-and-save, data arrays."""

import numpy as np

from eic_drake.errors import ModelFileError
from eic_drake.gp.cache import cache_path, cached_arrays, cached_or_trained, settings_hash


class _Model:
    def __init__(self, key):
        self.metadata = {"key": key}

    def save(self, path):
        path.write_text(self.metadata["key"])

    @classmethod
    def load(cls, path, platform, nominal):
        text = path.read_text()
        if text == "junk":
            raise ModelFileError("corrupted")
        return cls(text)


def test_settings_hash_is_order_free():
    assert settings_hash({"a": 1, "b": [1, 2]}) == settings_hash({"b": [1, 2], "a": 1})
    assert len(settings_hash({"a": 1})) == 16


def test_cached_or_trained(tmp_path, monkeypatch):
    monkeypatch.setenv("EIC_DRAKE_CACHE", str(tmp_path))
    (tmp_path / "gp").mkdir()
    calls = []

    def train():
        calls.append(1)
        return _Model("k1")

    assert cache_path("m.npz") == tmp_path / "gp" / "m.npz"
    assert cached_or_trained("m.npz", "k1", _Model, train, "p", "n").metadata["key"] == "k1"
    assert cached_or_trained("m.npz", "k1", _Model, train, "p", "n").metadata["key"] == "k1"
    assert len(calls) == 1  # the second one is a cache hit
    (tmp_path / "gp" / "m.npz").write_text("junk")
    cached_or_trained("m.npz", "k1", _Model, train, "p", "n")
    assert len(calls) == 2 and (tmp_path / "gp" / "m.npz").read_text() == "k1"


def test_cached_arrays(tmp_path):
    path = tmp_path / "d.npz"
    calls = []

    def collect():
        calls.append(1)
        return {"X": np.arange(3.0), "Y": np.ones(2), "t": np.zeros(1)}

    first = cached_arrays(path, collect, ("X", "Y"))
    second = cached_arrays(path, collect, ("X", "Y"))
    assert len(calls) == 1 and np.array_equal(first["X"], second["X"]) and set(second) == {"X", "Y"}
    path.write_bytes(b"not a zip")
    cached_arrays(path, collect, ("X", "Y"))
    assert len(calls) == 2
