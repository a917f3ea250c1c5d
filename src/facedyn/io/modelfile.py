"""One self-contained, versioned file for a fitted facedyn model.

A model file is a single ``.npz`` (a zip of ``.npy`` arrays, read with
``allow_pickle=False``) holding every array of the model plus a JSON header stored as a
``uint8`` array under the key ``"__header__"``. The header records

- ``"format"``: always ``"facedyn-model"``; ``"format_version"``: an int (:data:`FORMAT_VERSION`);
- ``"facedyn_version"``: the package version that wrote the file;
- ``"metadata"``: the caller's JSON-able dict. By convention it carries ``"parameters"``
  (the creation parameters, e.g. the config section) and ``"input_hashes"`` (name -> sha256
  of each input, e.g. ``hashlib.file_digest(f, "sha256")``);
- ``"components"`` and ``"arrays"``: a JSON tree describing each component, whose arrays are
  referenced by key into the npz;
- ``"array_sha256"``: the sha256 of every stored array, checked on load.

Components are serialised generically, so later stages add new kinds of component (audio
basis, shape model, mesh, compressed texture bytes) without changing this module: an
estimator is written as its class path, its constructor parameters (``get_params(deep=False)``
or, without it, the attributes named like ``__init__``'s arguments) and its learned
attributes (public names ending in ``_``). Values may be ndarrays (any non-object dtype;
arrays of ``str`` objects too), numpy scalars, Python scalars, ``bytes``, lists, tuples, dicts
and nested registered estimators or frozen dataclasses. On load each class is rebuilt only
if it is on the allow-list (:func:`register_component`); nothing is ever unpickled.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn._version import __version__
from facedyn.errors import (
    CorruptModelError,
    ModelFileError,
    ModelNotFoundError,
    ModelSerializationError,
    ModelVersionError,
)

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FacedynModel",
    "load_model",
    "register_component",
    "registered_components",
    "save_model",
]

FORMAT_NAME = "facedyn-model"
#: Version of the file layout this facedyn writes and reads (2: the identification of issue 12
#: stores method, offsets and initial states; version-1 models must be fitted again).
FORMAT_VERSION = 2
_HEADER_KEY = "__header__"

# Allow-list: import path -> class, or None until first use (imported lazily so that this
# module does not import the estimators' modules, nor fail if one is absent).
_REGISTRY: dict[str, type | None] = {
    "facedyn.identify.ica.DynamicICA": None,
    "facedyn.identify.sysid.DecoupledSubspaceID": None,
    "facedyn.identify.shape.ShapePCA": None,
}


# Modules of the flat layout before the stage subpackages: a model file written then names its
# classes by these paths (``facedyn.sysid.DecoupledSubspaceID``); they load from their new homes.
_MOVED_MODULES = {
    "facedyn.audio": "facedyn.speech.features",
    "facedyn.baselines": "facedyn.evaluate.baselines",
    "facedyn.ica": "facedyn.identify.ica",
    "facedyn.landmarks": "facedyn.tracking.landmarks",
    "facedyn.media": "facedyn.io.media",
    "facedyn.render": "facedyn.render.texture",
    "facedyn.shape": "facedyn.identify.shape",
    "facedyn.synthesis": "facedyn.synthesis.synthesizer",
    "facedyn.sysid": "facedyn.identify.sysid",
    "facedyn.tracking": "facedyn.tracking.params",
}


def _class_path(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _current_path(path: str) -> str:
    """A class path of a file written before the move, as it is now (others unchanged)."""
    for old, new in _MOVED_MODULES.items():
        if path.startswith(old + ".") and "." not in path[len(old) + 1 :]:
            return new + path[len(old) :]
    return path


def register_component(cls: type | str) -> type | str:
    """Add a class to the allow-list of classes a model file may rebuild.

    Usable as a decorator (``@register_component``) or with an import path string
    (``register_component("facedyn.speech.features.SpeechBasis")``), which is imported only when a
    file that needs it is loaded.

    Parameters
    ----------
    cls : type or str
        An estimator class (sklearn-style: parameters in ``__init__``, learned attributes
        ending in ``_``) or a frozen dataclass; or its ``"module.QualName"`` path.

    Returns
    -------
    type or str
        ``cls`` unchanged.

    Raises
    ------
    ModelSerializationError
        ``cls`` is neither a class nor a dotted path.
    """
    if isinstance(cls, str):
        if "." not in cls or not all(part.isidentifier() for part in cls.split(".")):
            raise ModelSerializationError(
                f"register_component({cls!r}): a path must look like 'package.module.Class'."
            )
        _REGISTRY.setdefault(cls, None)
        return cls
    if not isinstance(cls, type):
        raise ModelSerializationError(
            f"register_component expects a class or a 'module.Class' path, got "
            f"{type(cls).__name__}."
        )
    _REGISTRY[_class_path(cls)] = cls
    return cls


def registered_components() -> tuple[str, ...]:
    """Import paths of every class on the allow-list, sorted."""
    return tuple(sorted(_REGISTRY))


def _resolve(path: str, file: Path) -> type:
    path = _current_path(path)
    if path not in _REGISTRY:
        raise CorruptModelError(
            f"{file}: the model names class {path!r}, which is not on facedyn's allow-list; "
            "if you trust the file, call facedyn.io.modelfile.register_component() for it first."
        )
    cls = _REGISTRY[path]
    if cls is None:
        module, _, name = path.rpartition(".")
        try:
            obj: Any = importlib.import_module(module)
            for part in name.split("."):
                obj = getattr(obj, part)
        except (ImportError, AttributeError) as exc:
            raise CorruptModelError(
                f"{file}: class {path!r} needed by the model cannot be imported ({exc}); "
                "install the facedyn version that wrote the file."
            ) from exc
        if not isinstance(obj, type):
            raise CorruptModelError(f"{file}: {path!r} is not a class.")
        cls = _REGISTRY[path] = obj
    return cls


@dataclass(frozen=True)
class FacedynModel:
    """A fitted model: named components, extra raw arrays and JSON-able metadata.

    Attributes
    ----------
    components : dict of str to object
        E.g. ``{"system": DecoupledSubspaceID, "ica": DynamicICA, "shape": ShapePCA}``;
        values may be registered estimators or dataclasses, arrays, scalars, lists and dicts.
    arrays : dict of str to ndarray
        Extra raw arrays (mesh triangles, texture bytes as ``uint8`` ...).
    metadata : dict
        JSON-able; by convention ``"parameters"`` and ``"input_hashes"``.
    """

    components: dict[str, object] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)


def _array_sha256(a: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------------------
# encoding
# --------------------------------------------------------------------------------------
class _Encoder:
    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def _store(self, a: np.ndarray) -> str:
        key = f"a{len(self.arrays):05d}"
        self.arrays[key] = a
        return key

    def encode(self, value: Any, where: str) -> dict[str, Any]:
        if value is None:
            return {"t": "none"}
        if isinstance(value, bool):
            return {"t": "bool", "v": value}
        if isinstance(value, np.generic):
            arr = np.asarray(value)
            if arr.dtype.hasobject:
                raise ModelSerializationError(f"{where}: numpy object scalar cannot be saved.")
            return {"t": "npscalar", "key": self._store(arr)}
        if isinstance(value, int):
            return {"t": "int", "v": int(value)}
        if isinstance(value, float):
            return {"t": "float", "v": value if math.isfinite(value) else repr(value)}
        if isinstance(value, str):
            return {"t": "str", "v": value}
        if isinstance(value, bytes | bytearray):
            return {"t": "bytes", "key": self._store(np.frombuffer(bytes(value), np.uint8))}
        if isinstance(value, np.ndarray):
            if value.dtype.hasobject:
                if all(isinstance(x, str) for x in value.flat):
                    return {"t": "strarray", "key": self._store(value.astype(str))}
                raise ModelSerializationError(
                    f"{where}: object arrays cannot be saved without pickle; convert it to a "
                    "numeric or str dtype."
                )
            return {"t": "ndarray", "key": self._store(np.array(value, copy=True))}
        if isinstance(value, list | tuple):
            return {
                "t": "list" if isinstance(value, list) else "tuple",
                "items": [self.encode(x, f"{where}[{i}]") for i, x in enumerate(value)],
            }
        if isinstance(value, dict):
            return {
                "t": "dict",
                "items": [
                    [self.encode(k, f"{where} key"), self.encode(v, f"{where}[{k!r}]")]
                    for k, v in value.items()
                ],
            }
        cls = type(value)
        path = _class_path(cls)
        if path not in _REGISTRY or _REGISTRY[path] not in (None, cls):
            raise ModelSerializationError(
                f"{where}: objects of class {path} cannot be saved: only ndarrays, scalars, "
                "bytes, lists, dicts and allow-listed classes can. Decorate the class with "
                "facedyn.io.modelfile.register_component."
            )
        if dataclasses.is_dataclass(value):
            fields_ = {
                f.name: self.encode(getattr(value, f.name), f"{where}.{f.name}")
                for f in dataclasses.fields(value)
                if f.init
            }
            return {"t": "dataclass", "class": path, "fields": fields_}
        return {
            "t": "estimator",
            "class": path,
            "params": {k: self.encode(v, f"{where}.{k}") for k, v in _init_params(value).items()},
            "attrs": {
                k: self.encode(v, f"{where}.{k}")
                for k, v in sorted(vars(value).items())
                if k.endswith("_") and not k.startswith("_")
            },
        }


def _init_params(obj: Any) -> dict[str, Any]:
    if hasattr(obj, "get_params"):
        return dict(obj.get_params(deep=False))
    sig = inspect.signature(type(obj).__init__)
    out = {}
    for name, par in sig.parameters.items():
        if name == "self" or par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD):
            continue
        if not hasattr(obj, name):
            raise ModelSerializationError(
                f"{_class_path(type(obj))} has no attribute {name!r} for its __init__ "
                "parameter; estimators must store each parameter under its own name."
            )
        out[name] = getattr(obj, name)
    return out


def save_model(path: str | os.PathLike[str], model: FacedynModel) -> None:
    """Write ``model`` to one ``.npz`` file, atomically.

    Parameters
    ----------
    path : path-like
        Destination (conventionally ``.npz``; written exactly at this name).
    model : FacedynModel

    Raises
    ------
    ModelSerializationError
        A component holds a value that cannot be saved without pickle (an unregistered
        class, an object array ...), or the metadata is not JSON-able.
    """
    if not isinstance(model, FacedynModel):
        raise ModelSerializationError(
            f"save_model expects a FacedynModel, got {type(model).__name__}."
        )
    enc = _Encoder()
    components = {}
    for name, comp in model.components.items():
        if not isinstance(name, str):
            raise ModelSerializationError(f"component names must be str, got {name!r}.")
        components[name] = enc.encode(comp, f"component {name!r}")
    arrays = {}
    for name, arr in model.arrays.items():
        if not isinstance(name, str) or not isinstance(arr, np.ndarray):
            raise ModelSerializationError(
                f"model.arrays must map str to ndarray; entry {name!r} is {type(arr).__name__}."
            )
        arrays[name] = enc.encode(arr, f"array {name!r}")
    header = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "facedyn_version": __version__,
        "metadata": model.metadata,
        "components": components,
        "arrays": arrays,
        "array_sha256": {k: _array_sha256(a) for k, a in enc.arrays.items()},
    }
    try:
        text = json.dumps(header, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ModelSerializationError(
            f"model metadata is not JSON-able ({exc}); use str/int/float/bool/list/dict only."
        ) from exc
    entries = dict(enc.arrays)
    entries[_HEADER_KEY] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **entries)


# --------------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------------
class _Decoder:
    def __init__(self, arrays: dict[str, np.ndarray], file: Path) -> None:
        self.arrays = arrays
        self.file = file
        self.used: set[str] = set()

    def _bad(self, what: str) -> CorruptModelError:
        return CorruptModelError(
            f"{self.file}: malformed model header ({what}); the file is corrupt or was not "
            "written by facedyn.io.modelfile.save_model: re-create it."
        )

    def _array(self, node: dict) -> np.ndarray:
        key = node.get("key")
        if not isinstance(key, str) or key not in self.arrays:
            raise self._bad(f"reference to missing array {key!r}")
        self.used.add(key)
        return self.arrays[key]

    def decode(self, node: Any, depth: int = 0) -> Any:
        if depth > 200:
            raise self._bad("nesting too deep")
        if not isinstance(node, dict) or not isinstance(node.get("t"), str):
            raise self._bad(f"node {str(node)[:60]!r} is not a typed value")
        t = node["t"]
        if t == "none":
            return None
        if t in ("bool", "int", "str"):
            v = node.get("v")
            typ = {"bool": bool, "int": int, "str": str}[t]
            if type(v) is not typ:
                raise self._bad(f"{t} value {v!r}")
            return v
        if t == "float":
            v = node.get("v")
            if isinstance(v, str) and v in ("nan", "inf", "-inf"):
                return float(v)
            if type(v) not in (int, float):
                raise self._bad(f"float value {v!r}")
            return float(v)
        if t == "ndarray":
            return self._array(node).copy()
        if t == "npscalar":
            a = self._array(node)
            if a.ndim != 0:
                raise self._bad("numpy scalar is not 0-d")
            return a[()]
        if t == "strarray":
            a = self._array(node)
            if a.dtype.kind != "U":
                raise self._bad("str array has a non-str dtype")
            return a.astype(object)
        if t == "bytes":
            a = self._array(node)
            if a.dtype != np.uint8 or a.ndim != 1:
                raise self._bad("bytes are not a 1-d uint8 array")
            return a.tobytes()
        if t in ("list", "tuple"):
            items = node.get("items")
            if not isinstance(items, list):
                raise self._bad(f"{t} without items")
            out = [self.decode(x, depth + 1) for x in items]
            return out if t == "list" else tuple(out)
        if t == "dict":
            items = node.get("items")
            if not isinstance(items, list):
                raise self._bad("dict without items")
            out_d = {}
            for pair in items:
                if not isinstance(pair, list) or len(pair) != 2:
                    raise self._bad("dict item is not a [key, value] pair")
                key = self.decode(pair[0], depth + 1)
                try:
                    hash(key)
                except TypeError as exc:
                    raise self._bad("unhashable dict key") from exc
                out_d[key] = self.decode(pair[1], depth + 1)
            return out_d
        if t in ("estimator", "dataclass"):
            path = node.get("class")
            if not isinstance(path, str):
                raise self._bad(f"{t} without a class name")
            cls = _resolve(path, self.file)
            blocks = ("fields",) if t == "dataclass" else ("params", "attrs")
            decoded = {}
            for b in blocks:
                raw = node.get(b)
                if not isinstance(raw, dict):
                    raise self._bad(f"{path} without {b}")
                decoded[b] = {str(k): self.decode(v, depth + 1) for k, v in raw.items()}
            try:
                if t == "dataclass":
                    return cls(**decoded["fields"])
                obj = cls(**decoded["params"])
            except Exception as exc:  # the class rejected the stored parameters
                raise CorruptModelError(
                    f"{self.file}: cannot rebuild {path} from its stored parameters ({exc}); "
                    "the file does not match this facedyn's class: re-create it."
                ) from exc
            for k, v in decoded["attrs"].items():
                if not (k.endswith("_") and not k.startswith("_") and k.isidentifier()):
                    raise self._bad(f"attribute name {k!r} is not a learned attribute")
                setattr(obj, k, v)
            return obj
        raise self._bad(f"unknown value type {t!r}")


def _read_npz(file: Path) -> dict[str, np.ndarray]:
    """All entries of the npz, CRC-checked, without pickle; CorruptModelError otherwise."""
    try:
        raw = file.read_bytes()
    except IsADirectoryError as exc:
        raise ModelNotFoundError(
            f"{file} is a directory, not a model file; pass the path of the .npz model."
        ) from exc
    except OSError as exc:
        raise ModelFileError(f"{file}: cannot read the model file ({exc}).") from exc
    hint = "re-run the step that writes it (it may be truncated or not a facedyn model)"
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            bad = zf.testzip()
            if bad is not None:
                raise CorruptModelError(f"{file}: member {bad!r} fails its CRC check; {hint}.")
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except ModelFileError:
        raise
    except Exception as exc:  # zipfile / zlib / numpy format errors of every kind
        raise CorruptModelError(
            f"{file}: not a readable .npz model ({type(exc).__name__}: {exc}); {hint}."
        ) from exc


def load_model(path: str | os.PathLike[str]) -> FacedynModel:
    """Read a model file written by :func:`save_model`.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    FacedynModel
        Components rebuilt (allow-listed classes only), arrays and metadata.

    Raises
    ------
    ModelNotFoundError
        ``path`` does not exist or is a directory (also a ``FileNotFoundError``).
    CorruptModelError
        Truncated, not a zip/npz, not a facedyn model, a failed checksum, a malformed header
        or a class that is not on the allow-list.
    ModelVersionError
        The file's ``format_version`` is not the one this facedyn reads.
    """
    file = Path(path)
    if not file.exists():
        raise ModelNotFoundError(
            f"model file {file} does not exist; run the identification step that writes it "
            "or check the path."
        )
    if file.is_dir():
        raise ModelNotFoundError(
            f"{file} is a directory, not a model file; pass the path of the .npz model."
        )
    entries = _read_npz(file)
    if _HEADER_KEY not in entries:
        raise CorruptModelError(
            f"{file} is an .npz file but not a facedyn model (no {_HEADER_KEY!r} entry); "
            "load it with numpy.load, or write models with facedyn.io.modelfile.save_model."
        )
    hdr_arr = entries.pop(_HEADER_KEY)
    try:
        if hdr_arr.dtype != np.uint8 or hdr_arr.ndim != 1:
            raise ValueError(f"header array has dtype {hdr_arr.dtype} and shape {hdr_arr.shape}")
        header = json.loads(hdr_arr.tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise CorruptModelError(
            f"{file}: the model header is not valid UTF-8 JSON ({exc}); the file is corrupt: "
            "re-create it."
        ) from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise CorruptModelError(
            f"{file}: header does not declare format {FORMAT_NAME!r}; this is not a facedyn "
            "model file."
        )
    version = header.get("format_version")
    if type(version) is not int:
        raise CorruptModelError(f"{file}: header has no integer format_version ({version!r}).")
    if version != FORMAT_VERSION:
        newer = version > FORMAT_VERSION
        raise ModelVersionError(
            f"{file} has model format_version {version} (written by facedyn "
            f"{header.get('facedyn_version')!r}), but this facedyn {__version__} reads "
            f"format_version {FORMAT_VERSION} only; "
            + (
                "upgrade facedyn to load it."
                if newer
                else "re-create the model with this facedyn (or use the older facedyn)."
            )
        )
    sums = header.get("array_sha256")
    if not isinstance(sums, dict) or set(sums) != set(entries):
        raise CorruptModelError(
            f"{file}: the stored arrays do not match the header's list; the file is corrupt "
            "or was edited: re-create it."
        )
    for key, arr in entries.items():
        if sums[key] != _array_sha256(arr):
            raise CorruptModelError(
                f"{file}: array {key!r} fails its sha256 check; the file is corrupt: re-create it."
            )
    dec = _Decoder(entries, file)
    comps, arrs = header.get("components"), header.get("arrays")
    metadata = header.get("metadata")
    if not isinstance(comps, dict) or not isinstance(arrs, dict) or not isinstance(metadata, dict):
        raise dec._bad("components, arrays or metadata missing")
    try:
        components = {str(k): dec.decode(v) for k, v in comps.items()}
        arrays = {}
        for k, v in arrs.items():
            a = dec.decode(v)
            if not isinstance(a, np.ndarray):
                raise dec._bad(f"array {k!r} is not an ndarray")
            arrays[str(k)] = a
    except ModelFileError:
        raise
    except Exception as exc:  # any failure while rebuilding a component means a bad file
        raise CorruptModelError(
            f"{file}: cannot rebuild the model ({type(exc).__name__}: {exc}); re-create it."
        ) from exc
    return FacedynModel(components=components, arrays=arrays, metadata=metadata)
