"""Config and clip-table validation: every mistake names its key (or file, line, column)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

import facedyn
from facedyn.config import load_clips, schema_path, validate_config
from facedyn.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
SCHEMA = schema_path("config")
CLIPS_SCHEMA = schema_path("clips")


@pytest.mark.parametrize("name", ["config", "clips"])
def test_schemas_are_package_data_and_the_workflow_links_to_them(name):
    """One file per schema: inside the package (the command line finds it with
    importlib.resources, installed or not), and workflow/schemas/ holds relative links to it
    (the workflow reads them without importing facedyn)."""
    packaged = Path(facedyn.__file__).parent / "schemas" / f"{name}.schema.yaml"
    assert schema_path(name) == packaged and packaged.is_file()
    assert not packaged.is_symlink()
    link = REPO / "workflow" / "schemas" / f"{name}.schema.yaml"
    assert link.is_symlink() and not Path(link.readlink()).is_absolute()
    assert link.resolve() == packaged.resolve()


def test_unknown_schema_is_a_config_error():
    with pytest.raises(ConfigError, match=r"nope\.schema\.yaml is missing"):
        schema_path("nope")


@pytest.fixture
def config() -> dict:
    return yaml.safe_load((REPO / "config/config.yaml").read_text())


def test_default_config_is_valid_and_complete(config):
    out = validate_config(config, SCHEMA)
    assert out["tracking"]["max_points"] == 200
    assert out["audio"]["n_coeffs"] == 256


def test_defaults_are_filled_for_missing_sections():
    out = validate_config({"clips": "x.tsv"}, SCHEMA)
    assert out["audio"]["u_dim"] == 4
    assert out["tracking"]["stabilize"] == "similarity"


def test_every_schema_key_has_type_description_and_default():
    schema = yaml.safe_load(SCHEMA.read_text())

    def walk(node, where):
        if node.get("type") == "object" or "properties" in node:
            assert node.get("additionalProperties") is False, where
            for name, sub in node.get("properties", {}).items():
                assert "description" in sub, f"{where}.{name} has no description"
                assert "default" in sub, f"{where}.{name} has no default"
                assert "type" in sub or "enum" in sub, f"{where}.{name} has no type"
                walk(sub, f"{where}.{name}")

    walk(schema, "config")


@pytest.mark.parametrize(
    ("section", "typo"), [(None, "trackng"), ("tracking", "max_point"), ("audio", "u_dm")]
)
def test_misspelled_key_is_named(config, section, typo):
    bad = copy.deepcopy(config)
    (bad if section is None else bad[section])[typo] = 1
    with pytest.raises(ConfigError, match=typo):
        validate_config(bad, SCHEMA)


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("tracking", "max_points", -3),
        ("audio", "u_dim", 0),
        ("split", "train_fraction", 1.5),
        ("tracking", "mask", "lips"),
        ("audio", "log_power", "yes"),
    ],
)
def test_out_of_range_value_names_the_key(config, section, key, value):
    bad = copy.deepcopy(config)
    bad[section][key] = value
    with pytest.raises(ConfigError, match=rf"{section}\.{key}"):
        validate_config(bad, SCHEMA)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "clips.tsv"
    p.write_text(text)
    return p


def test_clip_table_reads(tmp_path):
    t = load_clips(_write(tmp_path, "clip\tvideo\na\ta.mp4\nb\tb.mp4\n"), CLIPS_SCHEMA)
    assert list(t.index) == ["a", "b"]
    assert (t["audio"] == "").all()


def test_clip_table_missing_column(tmp_path):
    with pytest.raises(ConfigError, match=r"missing column.*video"):
        load_clips(_write(tmp_path, "clip\tfile\na\ta.mp4\n"), CLIPS_SCHEMA)


def test_clip_table_duplicate_id(tmp_path):
    with pytest.raises(ConfigError, match=r"duplicate clip id.*a"):
        load_clips(_write(tmp_path, "clip\tvideo\na\ta.mp4\na\tb.mp4\n"), CLIPS_SCHEMA)


def test_clip_table_bad_id_names_line(tmp_path):
    with pytest.raises(ConfigError, match="line 3"):
        load_clips(_write(tmp_path, "clip\tvideo\nok\ta.mp4\nbad id\tb.mp4\n"), CLIPS_SCHEMA)


def test_clip_table_comma_separated_is_explained(tmp_path):
    with pytest.raises(ConfigError, match="tab-separated"):
        load_clips(_write(tmp_path, "clip,video\na,a.mp4\n"), CLIPS_SCHEMA)


def test_clip_table_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_clips(tmp_path / "nope.tsv", CLIPS_SCHEMA)


def test_every_key_is_documented_in_config_readme():
    schema = yaml.safe_load(SCHEMA.read_text())
    readme = (REPO / "config" / "README.md").read_text()
    missing = []
    for name, sub in schema["properties"].items():
        children = sub.get("properties")
        if not children:
            if f"`{name}`" not in readme:
                missing.append(name)
            continue
        for child in children:
            if f"{name}.{child}" not in readme:
                missing.append(f"{name}.{child}")
    assert not missing, f"config/README.md does not document {missing}"


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"name": "b", "clips": "b.tsv", "modle": {}}, r"unknown key 'datasets\.0\.modle'"),
        ({"name": "b"}, r"key 'datasets\.0': 'clips' is a required property"),
        ({"name": "b c", "clips": "b.tsv"}, r"key 'datasets\.0\.name': 'b c' does not match"),
    ],
    ids=["typo", "no-clips", "bad-name"],
)
def test_bad_datasets_entry_is_named(config, entry, message):
    with pytest.raises(ConfigError, match=rf"my\.yaml: {message}"):
        validate_config({**config, "datasets": [entry]}, SCHEMA, where="my.yaml")


def test_datasets_list_validates_with_its_overrides_left_for_the_merge(config):
    entry = {"name": "s2", "clips": "s2.tsv", "model": {"n_det": 4}}
    out = validate_config({**config, "datasets": [entry]}, SCHEMA)
    assert out["datasets"][0]["model"] == {"n_det": 4}  # no section defaults filled in
    assert validate_config(config, SCHEMA)["datasets"] == []  # the one-dataset form


def test_grid_all_runs_grid_yaml_protocol_on_34_speakers():
    """config/grid_all.yaml (not run here: it needs all of GRID) differs from grid.yaml only in
    naming one dataset per speaker."""
    one = yaml.safe_load((REPO / "config/grid.yaml").read_text())
    many = yaml.safe_load((REPO / "config/grid_all.yaml").read_text())
    names = [d["name"] for d in validate_config(many, SCHEMA)["datasets"]]
    assert names == [f"grid_s{n}" for n in range(1, 35)]
    assert many["datasets"][0]["clips"] == one["clips"]
    for key in ("dataset", "clips", "clips_root"):
        one.pop(key)
    many.pop("datasets")
    assert many == one
