"""One home per parameter: every key of the config schema against its stage's dataclass.

The schema (``facedyn/schemas/config.schema.yaml``) is what the workflow validates a config
with before it imports facedyn; the dataclass is what every stage, the command line and the
Python API use. For every key of every section they must say the same: the default, the type,
and each bound, probed on both sides (the bound itself, the value just outside it, values far
away, other types and null), so that a value one of them accepts the other accepts too.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import re
import types
import typing
from pathlib import Path

import jsonschema
import pytest

from facedyn._params import Bounds, bounds_of, from_mapping
from facedyn.config import load_schema, schema_path
from facedyn.data.demo import DemoParams
from facedyn.errors import ConfigError, FacedynError
from facedyn.evaluate.params import EvaluateParams
from facedyn.evaluate.split import SplitParams
from facedyn.identify.orders import SweepParams
from facedyn.pipeline._common import (
    as_audio_params,
    as_evaluate_params,
    as_fit_params,
    as_synthesis_params,
    as_tracking_params,
)
from facedyn.speech.features import AudioParams
from facedyn.synthesis.synthesizer import FitParams, SynthesisParams
from facedyn.tracking import params as tracking_params
from facedyn.tracking.params import TrackingParams

REPO = Path(__file__).resolve().parents[1]
SCHEMA = load_schema(schema_path("config"))

#: section -> (its dataclass, what the stages build it with from the config's mapping)
SECTIONS = {
    "tracking": (TrackingParams, as_tracking_params),
    "audio": (AudioParams, as_audio_params),
    "split": (SplitParams, SplitParams.from_config),
    "model": (FitParams, as_fit_params),
    "synthesis": (SynthesisParams, as_synthesis_params),
    "evaluate": (EvaluateParams, as_evaluate_params),
    "sweep": (SweepParams, SweepParams.from_config),
    "demo": (DemoParams, lambda d: from_mapping(DemoParams, d, "demo")),
}
#: Keys only the workflow reads (its clip tables, datasets and job batches): their one home is
#: the schema, and no stage has a dataclass for them.
WORKFLOW_ONLY = {"dataset", "clips", "clips_root", "datasets", "jobs"}

#: Values the dataclass accepts and the schema refuses, each with why (the only such values).
DATACLASS_ONLY = {
    # `facedyn fit` without a config trains on every frame; the workflow's split must leave a
    # test part, so its schema stops below 1 (and says so before any job runs).
    ("split", "train_fraction"): [1, 1.0],
}
#: Other fields a probe sets, so that a rule between two fields does not decide it.
TRIANGLE = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]
CONTEXT = {
    ("tracking", "min_points"): {"max_points": 2000},
    ("tracking", "max_points"): {"min_points": 3},
    ("tracking", "mask"): {"polygon": TRIANGLE, "mask_image": "mask.png"},
}
#: Rules between the elements of one key that the schema cannot state: where a value the
#: schema accepts breaks one, the dataclass must refuse it.
CROSS = {("tracking", "face_fraction"): lambda f: f[0] < f[1] and f[2] < f[3]}

KEYS = [(s, k) for s in SECTIONS for k in SCHEMA["properties"][s]["properties"]]
IDS = [f"{s}.{k}" for s, k in KEYS]
NONE_TYPE = type(None)


def _field(section: str, key: str) -> dataclasses.Field:
    cls = SECTIONS[section][0]
    return {f.name: f for f in dataclasses.fields(cls)}[key]


def _hint(section: str, key: str):
    return typing.get_type_hints(SECTIONS[section][0])[key]


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, list | tuple) else v


def _alternatives(hint) -> tuple:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return (hint,)


def test_every_section_has_a_dataclass_and_every_key_a_field():
    assert set(SCHEMA["properties"]) == set(SECTIONS) | WORKFLOW_ONLY
    for section, (cls, _) in SECTIONS.items():
        keys = set(SCHEMA["properties"][section]["properties"])
        fields = {f.name for f in dataclasses.fields(cls)}
        assert keys == fields, f"{section}: the schema's keys and {cls.__name__}'s fields differ"


@pytest.mark.parametrize(("section", "key"), KEYS, ids=IDS)
def test_default_is_the_dataclass_default(section, key):
    sub = SCHEMA["properties"][section]["properties"][key]
    default = _field(section, key).default
    assert _plain(sub["default"]) == _plain(default)
    assert type(sub["default"]) is type(default) or {type(sub["default"]), type(default)} in (
        {int, float},
        {list, tuple},
    )
    assert jsonschema.Draft202012Validator(sub).is_valid(sub["default"])


# ---------------------------------------------------------------------------------- types
_PY = {"integer": int, "number": float, "string": str, "boolean": bool, "array": tuple}


def _schema_types(sub: dict) -> set:
    if "type" in sub:
        names = [sub["type"]] if isinstance(sub["type"], str) else sub["type"]
        return {NONE_TYPE if n == "null" else _PY[n] for n in names}
    return {NONE_TYPE if v is None else type(v) for v in sub["enum"]}


def _assert_same_types(sub: dict, hint, where: str) -> None:
    kinds = _alternatives(hint)
    assert _schema_types(sub) == {typing.get_origin(k) or k for k in kinds}, where
    arrays = [k for k in kinds if (typing.get_origin(k) or k) is tuple]
    if not arrays:
        return
    args = typing.get_args(arrays[0])
    if len(args) == 2 and args[1] is Ellipsis:
        assert "maxItems" not in sub, f"{where}: a tuple of any length"
        _assert_same_types(sub["items"], args[0], f"{where}[]")
    else:
        assert sub["minItems"] == sub["maxItems"] == len(args), f"{where}: {len(args)} elements"
        for i, a in enumerate(args):
            _assert_same_types(sub["items"], a, f"{where}[{i}]")


@pytest.mark.parametrize(("section", "key"), KEYS, ids=IDS)
def test_type_is_the_dataclass_annotation(section, key):
    sub = SCHEMA["properties"][section]["properties"][key]
    _assert_same_types(sub, _hint(section, key), f"{section}.{key}")


# --------------------------------------------------------------------------------- bounds
def _limits(sub: dict, b: Bounds, integer: bool) -> list:
    """Each bound of the schema and of the dataclass, with its neighbours on both sides,
    and values far from every bound."""
    edges = [
        sub[k] for k in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum") if k in sub
    ]
    edges += [x for x in (b.ge, b.gt, b.le, b.lt) if x is not None]
    out = []
    for x in edges:
        if integer:
            out += [int(x) - 1, int(x), int(x) + 1]
        else:
            out += [x, math.nextafter(x, -math.inf), math.nextafter(x, math.inf)]
    far = [0, 1, -1, 10**6, -(10**6)]
    return out + (far if integer else [float(v) for v in far] + [0.5])


def candidates(sub: dict, b: Bounds) -> list:
    """Values to probe a key with: inside, on and just outside each bound, other types, null."""
    kinds = _schema_types(sub)
    out: list = [None]
    if "enum" in sub:
        out += [*sub["enum"], *(b.choices or ()), "bogus", 1]
    if bool in kinds:
        out += [True, False, 1, "yes"]
    if int in kinds and "enum" not in sub:
        out += [*_limits(sub, b, integer=True), 2.5, "3", True]
    if float in kinds:
        out += [*_limits(sub, b, integer=False), "3", True]
    if str in kinds and "enum" not in sub:
        out += ["mask.png", 1]
    if tuple in kinds:
        out += _arrays(sub, b)
    return out


def _arrays(sub: dict, b: Bounds) -> list:
    items = sub["items"]
    inner = candidates(items, b.item or Bounds())
    valid = [v for v in inner if jsonschema.Draft202012Validator(items).is_valid(v)]
    default = sub.get("default") or []
    base = list(default) or [valid[0]] * max(sub.get("minItems", 1), 1)
    out = [[], "abc", base, [*base, valid[0]]]
    if len(base) > 1:
        out.append(base[:-1])
    for e in inner:
        for i in range(len(base)):
            out.append([*base[:i], e, *base[i + 1 :]])
    return out


def _dataclass_accepts(section: str, key: str, value) -> bool:
    _, build = SECTIONS[section]
    try:
        build({**CONTEXT.get((section, key), {}), key: value})
    except FacedynError:
        return False
    return True


@pytest.mark.parametrize(("section", "key"), KEYS, ids=IDS)
def test_bounds_agree_on_both_sides_of_every_limit(section, key):
    """A value the schema accepts, the dataclass accepts, and the other way round."""
    sub = SCHEMA["properties"][section]["properties"][key]
    schema = jsonschema.Draft202012Validator(sub)
    cross = CROSS.get((section, key))
    only = DATACLASS_ONLY.get((section, key), [])
    probed = candidates(sub, bounds_of(_field(section, key)))
    assert len(probed) >= 3  # at least null, one accepted value and one of another type
    disagree = []
    for value in probed:
        by_schema, by_class = schema.is_valid(value), _dataclass_accepts(section, key, value)
        if cross is not None and by_schema and not cross(value):
            assert not by_class, f"{section}.{key}={value!r} breaks a rule between its elements"
        elif any(value == v and type(value) is type(v) for v in only):
            assert (by_schema, by_class) == (False, True), f"{section}.{key}={value!r}"
        elif by_schema != by_class:
            disagree.append((value, by_schema, by_class))
    assert not disagree, f"{section}.{key}: (value, schema accepts, dataclass accepts) {disagree}"


#: Where the dataclass's bounds are wider than the schema's (DATACLASS_ONLY says why).
WIDER = {("split", "train_fraction"): {"lt": None, "le": 1}}


def _schema_bounds(s: dict) -> dict:
    names = {"ge": "minimum", "gt": "exclusiveMinimum", "le": "maximum", "lt": "exclusiveMaximum"}
    return {attr: s.get(name) for attr, name in names.items()}


@pytest.mark.parametrize(("section", "key"), KEYS, ids=IDS)
def test_bounds_are_the_same_numbers(section, key):
    """The dataclass states the schema's bounds (the probes above find where they differ)."""
    sub = SCHEMA["properties"][section]["properties"][key]
    b = bounds_of(_field(section, key))
    want = {**_schema_bounds(sub), **WIDER.get((section, key), {})}
    assert {k: getattr(b, k) for k in want} == want
    if b.choices is not None:  # (sweep's criteria are checked against CRITERIA by hand)
        assert set(b.choices) == set(sub["enum"])
    if "maxItems" not in sub:
        assert b.min_len == sub.get("minItems"), "the fewest elements"
    if "items" in sub:
        item = b.item or Bounds()
        assert {k: getattr(item, k) for k in want} == _schema_bounds(sub["items"])
        if "enum" in sub["items"]:
            assert set(item.choices) == set(sub["items"]["enum"])


# -------------------------------------------------------------------------- the converters
@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_an_unknown_key_is_named_with_the_allowed_ones(section):
    cls, build = SECTIONS[section]
    with pytest.raises(ConfigError) as exc:
        build({"smaples": 3})
    text = str(exc.value)
    assert f"{section}.smaples" in text
    for f in dataclasses.fields(cls):
        assert f.name in text


def test_evaluate_params_no_longer_drops_an_unknown_key():
    """The evaluate rules read their section through as_evaluate_params: a typo there was
    dropped silently (the default stood); now it stops the rule, naming the key."""
    from facedyn.pipeline import evaluate

    assert evaluate.as_evaluate_params is as_evaluate_params
    with pytest.raises(ConfigError, match=r"evaluate\.bootstrp.*bootstrap_seed"):
        as_evaluate_params({"bootstrp": 500, "samples": 4})
    assert as_evaluate_params({"samples": 4}).samples == 4


def test_lists_of_the_config_become_the_dataclass_tuples():
    tp = as_tracking_params({"mask": "polygon", "polygon": TRIANGLE, "face_fraction": [0, 1, 0, 1]})
    assert tp.polygon == tuple(tuple(p) for p in TRIANGLE)
    assert tp.face_fraction == (0, 1, 0, 1)
    assert SweepParams.from_config({"n_det": [1, None]}).n_det == (1, None)
    hash(tp)  # frozen and made of tuples: usable as a key


def test_a_bad_value_names_section_key_value_and_range():
    with pytest.raises(
        ConfigError, match=r"tracking\.max_level=7 is invalid: it must be in \[0, 6\]"
    ):
        TrackingParams(max_level=7)
    with pytest.raises(ConfigError, match=r"evaluate\.block_seconds=0 .* must be in \(0, 60\]"):
        EvaluateParams(block_seconds=0)
    with pytest.raises(ConfigError, match=r"demo\.seconds=0\.5 .* must be in \[1, 600\]"):
        DemoParams(seconds=0.5)
    with pytest.raises(ConfigError, match=r"model\.n_det=2\.0 .* must be an integer"):
        FitParams(n_det=2.0)
    with pytest.raises(ConfigError, match=r"sweep\.u_dim=\(4, 0\) .* element 0"):
        SweepParams(u_dim=(4, 0))


# ---------------------------------------------------------------------------- descriptions
_ENTRY = re.compile(r"^    ([a-z_]+(?:, [a-z_]+)*) : (.*)$", re.M)


def _documented(cls) -> dict[str, str]:
    """Each field's numpydoc line ``name : type[, default X]`` of the class docstring."""
    doc = cls.__doc__.split("Parameters\n    ----------\n", 1)[1]
    return {name: rest for names, rest in _ENTRY.findall(doc) for name in names.split(", ")}


@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_docstring_documents_every_field_and_states_its_own_default(section):
    cls = SECTIONS[section][0]
    entries = _documented(cls)
    for f in dataclasses.fields(cls):
        assert f.name in entries, f"{cls.__name__} does not document {f.name}"
        said = re.search(r"default (.+)$", entries[f.name])
        if said:  # a docstring need not say the default; if it does, it says the code's
            assert _plain(ast.literal_eval(said.group(1))) == _plain(f.default), f.name


#: Face-size rules of the tracker: field -> its constant (fraction, lower, upper bound in px).
AUTO = {
    "block_size": tracking_params._AUTO_BLOCK,
    "win_size": tracking_params._AUTO_WIN,
    "refine_win_size": tracking_params._AUTO_REFINE_WIN,
    "fb_threshold": tracking_params._AUTO_FB,
    "refine_max_shift": tracking_params._AUTO_SHIFT,
}


def _readme_row(key: str) -> str:
    text = (REPO / "config" / "README.md").read_text()
    return re.search(rf"^\| `tracking\.{key}` \|.*$", text, re.M).group(0)


def _entry(cls, key: str) -> str:
    """The whole numpydoc entry of field ``key`` in the class docstring."""
    doc = cls.__doc__
    start = doc.index(f"\n    {key} :") + 1
    nxt = _ENTRY.search(doc, start + 1)
    return doc[start : nxt.start() if nxt else len(doc)]


@pytest.mark.parametrize("key", sorted(AUTO))
def test_face_size_rules_are_described_with_the_numbers_of_the_code(key):
    """``refine_win_size`` said 5 % where the code used 4.5 %: every text now says the
    code's fraction, and its px range where it gives one."""
    frac, lo, hi = AUTO[key]
    texts = {
        "docstring": _entry(TrackingParams, key),
        "schema": SCHEMA["properties"]["tracking"]["properties"][key]["description"],
        "config/README.md": _readme_row(key),
    }
    for where, text in texts.items():
        assert re.findall(r"(\d+(?:\.\d+)?) %", text) == [f"{100 * frac:g}"], (where, text)
        ranges = re.findall(r"\((\d+(?:\.\d+)?)-(\d+(?:\.\d+)?) px", text)
        assert ranges in ([], [(f"{lo:g}", f"{hi:g}")]), (where, text)
