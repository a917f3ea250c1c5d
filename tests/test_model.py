"""Tests of facedyn.io.modelfile: exact round trips, load errors, and a mutation fuzz."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import BaseEstimator

from facedyn.errors import (
    CorruptModelError,
    ModelFileError,
    ModelNotFoundError,
    ModelSerializationError,
    ModelVersionError,
)
from facedyn.identify.ica import DynamicICA
from facedyn.io.modelfile import (
    FORMAT_VERSION,
    FacedynModel,
    load_model,
    register_component,
    registered_components,
    save_model,
)


@register_component
class ToyEstimator(BaseEstimator):
    """A plain sklearn-style estimator: y = X coef_ + intercept_."""

    def __init__(self, alpha: float = 1.0, inner: object = None, name: str = "toy") -> None:
        self.alpha = alpha
        self.inner = inner
        self.name = name

    def fit(self, X: np.ndarray, y: np.ndarray) -> ToyEstimator:
        Xa = np.column_stack([X, np.ones(len(X))])
        sol = np.linalg.solve(Xa.T @ Xa + self.alpha * np.eye(Xa.shape[1]), Xa.T @ y)
        self.coef_ = sol[:-1]
        self.intercept_ = np.float64(sol[-1])
        self.n_iter_ = np.int64(1)
        self.scale_ = float("nan")
        self.converged_ = True
        self.labels_ = np.array(["a", "bc"], dtype=object)
        self.info_ = {"a": [1, 2.5, None, "s"], 3: (np.float32(1.5), b"\x00xy"), "inf": -math.inf}
        self.mask_ = np.array([[True, False]])
        self._cache = object()  # private state is not saved
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return X @ self.coef_ + self.intercept_


@register_component
@dataclass(frozen=True)
class ToyResult:
    values: np.ndarray
    label: str


class Unregistered(BaseEstimator):
    def __init__(self, a: int = 1) -> None:
        self.a = a


def _same(a: object, b: object, where: str = "") -> None:
    """Exact structural equality (types, dtypes, values, NaN-aware)."""
    assert type(a) is type(b), f"{where}: {type(a)} != {type(b)}"
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float | np.floating) and math.isnan(a):
        assert math.isnan(b), where
    elif dataclasses.is_dataclass(a):
        _same(vars(a), vars(b), where)
    elif hasattr(a, "get_params"):  # an estimator: scikit-learn's or facedyn._estimator's
        _same(a.get_params(deep=False), b.get_params(deep=False), f"{where}.params")
        _same(_learned(a), _learned(b), f"{where}.attrs")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _learned(est: object) -> dict:
    return {k: v for k, v in sorted(vars(est).items()) if k.endswith("_") and k[0] != "_"}


@pytest.fixture
def ica(rng, seed):
    S = np.column_stack([rng.laplace(size=600), rng.uniform(-1, 1, 600)])
    return DynamicICA(random_state=seed).fit(S @ rng.normal(size=(2, 2)).T)


@pytest.fixture
def model(ica, rng):
    X = rng.normal(size=(40, 3))
    toy = ToyEstimator(alpha=0.1, inner=ica).fit(X, X @ np.array([1.0, -2.0, 0.5]) + 3.0)
    return FacedynModel(
        components={
            "ica": ica,
            "toy": toy,
            "result": ToyResult(values=np.arange(4, dtype=np.int16), label="r"),
            "basis": np.linspace(0, 1, 6).reshape(2, 3).astype(np.float32),
        },
        arrays={
            "triangles": np.array([[0, 1, 2], [1, 2, 3]], dtype=np.int32),
            "texture_png": np.frombuffer(b"\x89PNG fake bytes", dtype=np.uint8),
        },
        metadata={"parameters": {"nd": 4, "ns": 3}, "input_hashes": {"clip": "ab" * 32}},
    )


@pytest.fixture
def saved(tmp_path, model) -> Path:
    path = tmp_path / "model.npz"
    save_model(path, model)
    return path


# --- round trips -------------------------------------------------------------------------
def test_round_trip_dynamic_ica_exact(saved, model, seed):
    loaded = load_model(saved)
    ica, ica2 = model.components["ica"], loaded.components["ica"]
    assert type(ica2) is DynamicICA
    assert ica2.get_params() == ica.get_params()
    learned = _learned(ica)
    assert set(_learned(ica2)) == set(learned) and "densities_" in learned
    for name in learned:
        _same(learned[name], getattr(ica2, name), name)
    for method in ("sample", "sample_innovations", "gaussian_sample_innovations"):
        a = getattr(ica, method)(100, np.random.default_rng(seed))
        b = getattr(ica2, method)(100, np.random.default_rng(seed))
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ica.transform(ica.sources_), ica2.transform(ica.sources_))


def test_round_trip_plain_estimator_and_extras(saved, model, rng):
    loaded = load_model(saved)
    _same(model.components, loaded.components, "components")
    _same(model.arrays, loaded.arrays, "arrays")
    assert loaded.metadata == model.metadata
    toy, toy2 = model.components["toy"], loaded.components["toy"]
    assert not hasattr(toy2, "_cache")
    assert type(toy2.n_iter_) is np.int64 and type(toy2.info_[3][0]) is np.float32
    assert toy2.labels_.dtype == object and toy2.info_[3][1] == b"\x00xy"
    X = rng.normal(size=(5, 3))
    np.testing.assert_array_equal(toy.predict(X), toy2.predict(X))
    # save(load(save(m))) stores the same header and arrays: the encoding is deterministic
    again = saved.with_name("again.npz")
    save_model(again, loaded)
    assert _header(again) == _header(saved)
    _same(_entries(again), _entries(saved), "entries")


def test_header_contents(saved):
    h = _header(saved)
    assert h["format"] == "facedyn-model" and h["format_version"] == FORMAT_VERSION == 2
    assert h["components"]["ica"]["class"] == "facedyn.identify.ica.DynamicICA"
    assert h["metadata"]["input_hashes"]["clip"] == "ab" * 32
    assert isinstance(h["facedyn_version"], str)
    for name in ("facedyn.identify.sysid.DecoupledSubspaceID", "facedyn.identify.shape.ShapePCA"):
        assert name in registered_components()


def test_loads_without_pickle(saved, model, monkeypatch):
    """load_model reads the file with numpy.load(allow_pickle=False) and never unpickles:
    with pickle disabled the round trip is still exact."""
    with np.load(saved, allow_pickle=False) as npz:
        assert "__header__" in npz.files and npz["__header__"].dtype == np.uint8
    real_load, calls = np.load, []

    def load(*args, **kwargs):
        calls.append(kwargs.get("allow_pickle", False))
        if calls[-1]:
            raise AssertionError("load_model called numpy.load with allow_pickle=True")
        return real_load(*args, **kwargs)

    def no_unpickling(*args, **kwargs):
        raise AssertionError("load_model unpickled something")

    monkeypatch.setattr(np, "load", load)
    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, no_unpickling)
    loaded = load_model(saved)
    assert calls == [False]
    _same(model.components, loaded.components, "components")
    _same(model.arrays, loaded.arrays, "arrays")
    assert loaded.metadata == model.metadata


#: Set by :func:`_unpickled`: whether a :class:`_Payload` was unpickled.
_UNPICKLED: list[bool] = []


def _unpickled() -> list:
    _UNPICKLED.append(True)
    return []


class _Payload:
    """Unpickling it calls :func:`_unpickled` (what a hostile model file would run)."""

    def __reduce__(self):
        return (_unpickled, ())


def test_a_pickled_entry_is_refused_not_unpickled(saved, tmp_path):
    _UNPICKLED.clear()
    bad = tmp_path / "pickled.npz"
    entries = _entries(saved)
    np.savez(bad, **entries, payload=np.array([_Payload()], dtype=object), allow_pickle=True)
    with pytest.raises(CorruptModelError, match=r"pickled\.npz: not a readable \.npz model"):
        load_model(bad)
    assert _UNPICKLED == []
    with np.load(bad, allow_pickle=True) as npz:  # the payload does run when unpickled
        npz["payload"]
    assert _UNPICKLED == [True]


# --- save errors -------------------------------------------------------------------------
def test_save_rejects_unregistered_and_object_arrays(tmp_path):
    path = tmp_path / "m.npz"
    with pytest.raises(ModelSerializationError, match=r"Unregistered.*register_component"):
        save_model(path, FacedynModel(components={"x": Unregistered()}))
    with pytest.raises(ModelSerializationError, match="object arrays"):
        save_model(path, FacedynModel(components={"x": np.array([1, "a", None], dtype=object)}))
    with pytest.raises(ModelSerializationError, match="JSON"):
        save_model(path, FacedynModel(metadata={"bad": np.zeros(2)}))
    with pytest.raises(ModelSerializationError, match="FacedynModel"):
        save_model(path, {"components": {}})
    assert not path.exists() and list(tmp_path.iterdir()) == []


def test_failed_save_leaves_existing_file(saved):
    before = saved.read_bytes()
    with pytest.raises(ModelSerializationError):
        save_model(saved, FacedynModel(components={"x": Unregistered()}))
    assert saved.read_bytes() == before


# --- load errors -------------------------------------------------------------------------
def _entries(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _header(path: Path) -> dict:
    return json.loads(_entries(path)["__header__"].tobytes().decode())


def _rewrite(path: Path, out: Path, edit) -> Path:
    entries = _entries(path)
    header = json.loads(entries["__header__"].tobytes().decode())
    edit(header, entries)
    entries["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(out, **entries)
    return out


def test_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(ModelNotFoundError, match=r"nope\.npz does not exist") as exc:
        load_model(path)
    assert isinstance(exc.value, FileNotFoundError)
    with pytest.raises(ModelNotFoundError, match="is a directory"):
        load_model(tmp_path)


def test_truncated_file(saved, tmp_path):
    data = saved.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 5):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        with pytest.raises(CorruptModelError, match=str(bad.name)):
            load_model(bad)


def test_random_bytes(tmp_path, rng):
    bad = tmp_path / "random.npz"
    bad.write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(CorruptModelError, match=r"not a readable \.npz model"):
        load_model(bad)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(CorruptModelError):
        load_model(empty)


def test_valid_npz_not_a_facedyn_model(tmp_path):
    path = tmp_path / "plain.npz"
    np.savez(path, x=np.arange(3))
    with pytest.raises(CorruptModelError, match="not a facedyn model"):
        load_model(path)
    other = tmp_path / "other.npz"
    np.savez(other, __header__=np.frombuffer(b'{"format": "other"}', dtype=np.uint8))
    with pytest.raises(CorruptModelError, match="not a facedyn model"):
        load_model(other)


@pytest.mark.parametrize("delta, hint", [(1, "upgrade facedyn"), (-1, "re-create the model")])
def test_other_format_version(saved, tmp_path, delta, hint):
    version = FORMAT_VERSION + delta

    def edit(h, _):
        h["format_version"] = version

    path = _rewrite(saved, tmp_path / "v.npz", edit)
    with pytest.raises(ModelVersionError, match=f"format_version {version}") as exc:
        load_model(path)
    msg = str(exc.value)
    assert f"reads format_version {FORMAT_VERSION}" in msg and hint in msg and "v.npz" in msg


def test_tampered_array_and_unknown_class(saved, tmp_path):
    def tamper(h, entries):
        key = h["components"]["basis"]["key"]
        entries[key] = entries[key] + 1

    with pytest.raises(CorruptModelError, match="sha256"):
        load_model(_rewrite(saved, tmp_path / "t.npz", tamper))

    def unknown(h, _):
        h["components"]["ica"]["class"] = "os.system"

    with pytest.raises(CorruptModelError, match=r"'os\.system'.*not on facedyn's allow-list"):
        load_model(_rewrite(saved, tmp_path / "u.npz", unknown))

    def bad_param(h, _):
        h["components"]["toy"]["params"]["nonsense"] = {"t": "int", "v": 1}

    with pytest.raises(CorruptModelError, match=r"cannot rebuild .*ToyEstimator"):
        load_model(_rewrite(saved, tmp_path / "p.npz", bad_param))

    def extra_array(_, entries):
        entries["zz"] = np.zeros(2)

    with pytest.raises(CorruptModelError, match="do not match the header"):
        load_model(_rewrite(saved, tmp_path / "e.npz", extra_array))


def test_mutation_fuzz(saved, tmp_path, seed):
    """200 randomly mutated files: each loads or raises a ModelFileError, nothing else."""
    rng = np.random.default_rng(seed)
    data = np.frombuffer(saved.read_bytes(), dtype=np.uint8)
    outcomes = {"loaded": 0, "error": 0}
    bad = tmp_path / "fuzz.npz"
    for i in range(200):
        buf = data.copy()
        kind = i % 4
        if kind == 0:  # flip a few bytes anywhere
            idx = rng.integers(0, buf.size, rng.integers(1, 8))
            buf[idx] ^= rng.integers(1, 256, idx.size).astype(np.uint8)
        elif kind == 1:  # truncate
            buf = buf[: rng.integers(0, buf.size)]
        elif kind == 2:  # overwrite a block near the end (zip central directory)
            start = rng.integers(max(0, buf.size - 400), buf.size - 8)
            buf[start : start + 8] = rng.integers(0, 256, 8, dtype=np.uint8)
        else:  # insert random bytes
            at = rng.integers(0, buf.size)
            buf = np.concatenate([buf[:at], rng.integers(0, 256, 16, dtype=np.uint8), buf[at:]])
        bad.write_bytes(buf.tobytes())
        try:
            load_model(bad)
        except ModelFileError as exc:
            assert "fuzz.npz" in str(exc)
            outcomes["error"] += 1
        else:
            outcomes["loaded"] += 1
    assert outcomes["error"] >= 190, outcomes


def test_header_fuzz(saved, tmp_path, seed):
    """Structurally mangled but checksummed headers also end in a ModelFileError."""
    rng = np.random.default_rng(seed)
    base = _header(saved)
    entries = _entries(saved)
    path = tmp_path / "h.npz"
    junk = [None, 1, "x", [], {}, {"t": "ndarray", "key": "missing"}, {"t": "?"}, [1, 2], 1.5]

    def mangle(node, depth=0):
        if isinstance(node, dict) and node and rng.random() < 0.5:
            k = list(node)[rng.integers(len(node))]
            node[k] = junk[rng.integers(len(junk))] if rng.random() < 0.3 else mangle(node[k])
        elif isinstance(node, list) and node:
            i = rng.integers(len(node))
            node[i] = junk[rng.integers(len(junk))] if rng.random() < 0.3 else mangle(node[i])
        return node

    for _ in range(100):
        h = mangle(json.loads(json.dumps(base)))
        entries["__header__"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez(buf, **entries)
        path.write_bytes(buf.getvalue())
        try:
            load_model(path)
        except ModelFileError:
            pass


def test_lazily_registered_shape_model_round_trip(tmp_path, rng):
    """A facedyn class on the lazy allow-list (imported by path on load) round-trips."""
    shape = pytest.importorskip("facedyn.identify.shape")
    pts = rng.normal(size=(30, 5, 2)) * 5 + 100
    pca = shape.ShapePCA(n_components=3).fit(pts)
    path = tmp_path / "shape.npz"
    save_model(path, FacedynModel(components={"shape": pca}))
    pca2 = load_model(path).components["shape"]
    assert type(pca2) is shape.ShapePCA
    _same(_learned(pca), _learned(pca2), "shape")
    np.testing.assert_array_equal(pca.transform(pts), pca2.transform(pts))
