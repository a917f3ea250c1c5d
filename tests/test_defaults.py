"""Each default has one home, the parameter dataclass of its stage: config/README.md and the
command line's options must agree with it (tests/test_params_schema.py holds the schema to
it, key by key: defaults, types and bounds)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
import yaml

from facedyn.cli import build_parser
from facedyn.config import load_schema, schema_path
from facedyn.data.demo import DemoParams
from facedyn.evaluate.params import EvaluateParams
from facedyn.evaluate.split import SplitParams
from facedyn.identify.orders import SweepParams
from facedyn.speech.features import AudioParams
from facedyn.synthesis.synthesizer import FitParams, SynthesisParams
from facedyn.tracking.params import TrackingParams

REPO = Path(__file__).resolve().parents[1]
SECTIONS = {
    "tracking": TrackingParams,
    "audio": AudioParams,
    "model": FitParams,
    "synthesis": SynthesisParams,
    "split": SplitParams,
    "evaluate": EvaluateParams,
    "sweep": SweepParams,
    "demo": DemoParams,
}
#: Sections only the workflow reads (no stage has a dataclass for them): the schema's default.
WORKFLOW_ONLY = ("jobs",)
#: The subcommands that take each section's options (every key is an option there).
COMMANDS = {
    "track": ["tracking"],
    "fit": ["tracking", "audio", "model"],
    "synthesize": ["synthesis"],
    "demo-clip": ["demo"],
}


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, list | tuple) else v


def _schema(section):
    return load_schema(schema_path("config"))["properties"][section]["properties"]


def test_config_readme_table_shows_the_dataclass_defaults():
    rows = re.findall(
        r"^\| `([a-z_]+)\.([a-z_]+)` \| ([^|]+) \|", (REPO / "config/README.md").read_text(), re.M
    )
    seen = set()
    for section, key, text in rows:
        value = yaml.safe_load(text.strip().strip("`"))
        if section in WORKFLOW_ONLY:
            default = _schema(section)[key]["default"]
        else:
            default = {f.name: f.default for f in dataclasses.fields(SECTIONS[section])}[key]
        assert _plain(value) == _plain(default), f"config/README.md: {section}.{key} = {text}"
        seen.add((section, key))
    want = {(s, f.name) for s, c in SECTIONS.items() for f in dataclasses.fields(c)}
    assert seen == want | {(s, k) for s in WORKFLOW_ONLY for k in _schema(s)}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_config_key_of_a_section_is_an_option(command):
    sub = build_parser()._subparsers._group_actions[0].choices[command]
    dests = {a.dest for a in sub._actions}
    if command != "demo-clip":  # (the demo clip has no input the config names)
        assert "config" in dests  # --config my.yaml, the file the workflow takes
    for section in COMMANDS[command]:
        for key in _schema(section):
            assert f"{section}.{key}" in dests, f"facedyn {command} has no option for {key}"


def test_options_default_to_the_config_then_the_dataclass(tmp_path):
    """Not given: the config file's value; given: the option; neither: the dataclass."""
    from facedyn.cli import _section

    cfg = tmp_path / "my.yaml"
    cfg.write_text(yaml.safe_dump({"tracking": {"min_distance": 3, "stabilize": "similarity"}}))
    parser = build_parser()
    args = parser.parse_args(
        ["track", "v.mp4", "--out", "t.npz", "--config", str(cfg), "--fb-threshold", "2"]
    )
    got = TrackingParams(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in _section(args, "tracking").items()}
    )
    assert (got.min_distance, got.stabilize, got.fb_threshold) == (3, "similarity", 2.0)
    assert got.max_points == TrackingParams().max_points
    args = parser.parse_args(["fit", "a.mp4", "--out", "m.npz", "--lead-ms", "auto"])
    assert _section(args, "audio") == {"lead_ms": None}


def test_demo_clip_options_default_to_demo_params(tmp_path, monkeypatch):
    """``facedyn demo-clip`` (what rule demo_clip runs) takes the demo section's keys as its
    options, checked by DemoParams; given none, it makes DemoParams' clip."""
    from facedyn import cli
    from facedyn.errors import ConfigError

    seen = {}
    monkeypatch.setattr(
        "facedyn.data.demo.make_demo", lambda out, **kw: seen.update(kw) or _Clip(out)
    )
    assert cli.main(["demo-clip", "--out", str(tmp_path)]) == 0
    assert seen == {"seed": DemoParams.seed, "seconds": DemoParams.seconds, "progress": True}
    assert cli.main(["demo-clip", "--out", str(tmp_path), "--seed", "3", "--seconds", "4"]) == 0
    assert (seen["seed"], seen["seconds"]) == (3, 4.0)
    args = build_parser().parse_args(["demo-clip", "--out", "d", "--seconds", "0.5"])
    with pytest.raises(ConfigError, match=r"demo\.seconds=0\.5"):
        cli._run_demo_clip(args)


class _Clip:
    def __init__(self, out):
        self.video = self.wav = self.truth = out


#: Functions whose default argument is a config key's: (module:function, argument, the
#: dataclass and its field). The samples per clip were 1, 5, 5 and 3 here before.
SIGNATURE_DEFAULTS = [
    ("facedyn.pipeline.synthesize:synthesize_audio", "samples", SynthesisParams, "samples"),
    ("facedyn.pipeline.synthesize:synthesize_audio", "seed", SynthesisParams, "seed"),
    ("facedyn.pipeline.synthesize:synthesize_test", "samples", SynthesisParams, "samples"),
    ("facedyn.pipeline.synthesize:synthesize_test", "calibrated", SynthesisParams, "calibrated"),
    ("facedyn.pipeline.sweep:sweep_point", "samples", SweepParams, "samples"),
    ("facedyn.pipeline.sweep:sweep_point", "seed", SynthesisParams, "seed"),
    ("facedyn.pipeline.sweep:sweep_point", "features", AudioParams, "features"),
    (
        "facedyn.pipeline.sweep:sweep_point",
        "validation_fraction",
        SweepParams,
        "validation_fraction",
    ),
    ("facedyn.pipeline.sweep:sweep_points", "samples", SweepParams, "samples"),
    ("facedyn.pipeline.sweep:sweep_points", "seed", SynthesisParams, "seed"),
    (
        "facedyn.pipeline.sweep:sweep_points",
        "validation_fraction",
        SweepParams,
        "validation_fraction",
    ),
    ("facedyn.pipeline.evaluate:evaluate_clip", "seed", SynthesisParams, "seed"),
    ("facedyn.pipeline.evaluate:evaluate_clip", "calibrated", SynthesisParams, "calibrated"),
    ("facedyn.pipeline.render:render_test", "n_filmstrip", EvaluateParams, "filmstrip_frames"),
    ("facedyn.pipeline._inputs:test_part", "block_seconds", EvaluateParams, "block_seconds"),
    ("facedyn.pipeline._inputs:test_part", "landmarks", EvaluateParams, "landmarks"),
    (
        "facedyn.pipeline.speech:audio_features_clip",
        "train_fraction",
        SplitParams,
        "train_fraction",
    ),
    ("facedyn.pipeline.summary:summarize", "n_resamples", EvaluateParams, "bootstrap"),
    ("facedyn.pipeline.summary:summarize", "seed", EvaluateParams, "bootstrap_seed"),
    ("facedyn.evaluate.bootstrap:PairedBootstrap", "n_resamples", EvaluateParams, "bootstrap"),
    ("facedyn.evaluate.bootstrap:compare_methods", "n_resamples", EvaluateParams, "bootstrap"),
    ("facedyn.evaluate.bootstrap:compare_methods", "seed", EvaluateParams, "bootstrap_seed"),
    ("facedyn.evaluate.claims:paper_claims", "n_resamples", EvaluateParams, "bootstrap"),
    ("facedyn.synthesis.synthesizer:Synthesizer", "seed", SynthesisParams, "seed"),
    (
        "facedyn.synthesis.synthesizer:Synthesizer.synthesize",
        "n_samples",
        SynthesisParams,
        "samples",
    ),
    ("facedyn.speech.features:frame_periodograms", "window_ms", AudioParams, "window_ms"),
    ("facedyn.speech.features:frame_periodograms", "n_coeffs", AudioParams, "n_coeffs"),
    ("facedyn.speech.features:StreamingPeriodogram", "log_power", AudioParams, "log_power"),
    ("facedyn.data.demo:make_demo", "seed", DemoParams, "seed"),
    ("facedyn.data.demo:make_demo", "seconds", DemoParams, "seconds"),
]


@pytest.mark.parametrize(("where", "arg", "cls", "key"), SIGNATURE_DEFAULTS)
def test_function_defaults_are_the_dataclass_defaults(where, arg, cls, key):
    import importlib
    import inspect

    module, name = where.split(":")
    obj = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    default = inspect.signature(obj).parameters[arg].default
    assert default == getattr(cls, key) and type(default) is type(getattr(cls, key))


def test_command_line_defaults_are_the_dataclass_defaults():
    sub = build_parser()._subparsers._group_actions[0].choices
    train = {a.dest: a.default for a in sub["audio-features"]._actions}["train_fraction"]
    assert train == SplitParams.train_fraction
