"""Validation of the workflow configuration and the clip table.

The schemas ship inside the package (``facedyn/schemas/config.schema.yaml`` and
``clips.schema.yaml``, package data of the wheel); ``workflow/schemas/`` holds symbolic links
to them, which the workflow validates with first thing in ``workflow/rules/common.smk``,
without importing facedyn. The command line reads ``--config`` files with :func:`read_config`
against the same schema, found with :mod:`importlib.resources`, so an installed facedyn
validates a config outside any checkout. In both, a misspelled key or an out-of-range value
stops the run with a message naming the key.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jsonschema
import yaml

from facedyn.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["load_clips", "load_schema", "read_config", "schema_path", "validate_config"]


def schema_path(name: str) -> Path:
    """Path of the package's ``schemas/{name}.schema.yaml`` (``config`` or ``clips``).

    The command line validates ``--config`` files against the same schema as the workflow
    (whose ``workflow/schemas/`` links to these files), so a config means the same in both.

    Raises
    ------
    ConfigError
        No such schema in the installed package (an unknown ``name``, or an installation
        without its package data).
    """
    res = files("facedyn") / "schemas" / f"{name}.schema.yaml"
    if not res.is_file():
        raise ConfigError(
            f"the schema {name}.schema.yaml is missing from the installed facedyn "
            f"({files('facedyn')}); reinstall it (`pip install .` from a checkout ships "
            "facedyn/schemas as package data)."
        )
    return Path(str(res))


def read_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a workflow config file (YAML), validate it and fill in every default.

    Raises
    ------
    ConfigError
        The file is missing or not YAML, or it breaks the schema (the key is named).
    """
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(
            f"config file {p} cannot be read ({exc.strerror}); check the path."
        ) from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {p} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of keys (see config/README.md).")
    return validate_config(data, schema_path("config"), where=str(p))


def load_schema(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a JSON Schema written in YAML (with libyaml where PyYAML has it: about ten times
    faster for the config schema, read on every parse and command; README "Speed")."""
    with open(path, encoding="utf-8") as fh:
        return yaml.load(fh, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def _key_path(error: jsonschema.ValidationError) -> str:
    parts = [str(p) for p in error.absolute_path]
    return ".".join(parts) if parts else "(top level)"


def _describe(error: jsonschema.ValidationError, schema: Mapping[str, Any], where: str) -> str:
    key = _key_path(error)
    if error.validator == "additionalProperties":
        extra = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        allowed = ", ".join(sorted(error.schema.get("properties", {})))
        prefix = "" if key == "(top level)" else f"{key}."
        names = ", ".join(f"'{prefix}{k}'" for k in extra)
        return (
            f"{where}: unknown key {names}. Allowed keys here: {allowed}. "
            "Check the spelling (config/README.md lists every key)."
        )
    desc = error.schema.get("description", "")
    hint = f" ({desc})" if desc else ""
    return f"{where}: key '{key}': {error.message}{hint}."


def _fill_defaults(instance: dict[str, Any], schema: Mapping[str, Any]) -> None:
    for name, sub in schema.get("properties", {}).items():
        if name not in instance and "default" in sub:
            instance[name] = copy.deepcopy(sub["default"])
        if isinstance(instance.get(name), dict) and sub.get("type") == "object":
            _fill_defaults(instance[name], sub)


def validate_config(
    config: Mapping[str, Any], schema_path: str | os.PathLike[str], where: str = "config"
) -> dict[str, Any]:
    """Validate ``config`` against the schema and return a copy with defaults filled in.

    Parameters
    ----------
    config : mapping
        The configuration as loaded from YAML.
    schema_path : path
        JSON Schema (draft 2020-12) in YAML, with ``additionalProperties: false`` everywhere.
    where : str
        Name of the configuration source, used in messages (e.g. the config file path).

    Returns
    -------
    dict
        The validated configuration, every default set.

    Raises
    ------
    ConfigError
        On the first violation (the most deeply nested one), naming the key and the rule.
    """
    schema = load_schema(schema_path)
    filled = copy.deepcopy(dict(config))
    _fill_defaults(filled, schema)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(filled), key=lambda e: (-len(e.absolute_path), e.path))
    if errors:
        raise ConfigError(_describe(errors[0], schema, where))
    return filled


def load_clips(
    path: str | os.PathLike[str],
    schema_path: str | os.PathLike[str],
    root: str | os.PathLike[str] | None = None,
) -> pd.DataFrame:
    """Read and validate the clip table (TSV, one row per clip), indexed by clip id.

    Relative ``video``, ``audio`` and ``truth`` paths are resolved against ``root`` when it is
    given (the config's ``clips_root``), else left relative to the working directory.

    Raises
    ------
    ConfigError
        If the file is missing, a column is missing or unknown, a clip id repeats, or a value
        breaks the schema; the message names the file, the row and the column.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            f"clip table {path} not found: set 'clips:' in the config to a TSV with columns "
            "clip, video[, audio]."
        )
    import pandas as pd  # here: `facedyn track` and the --help need no pandas

    table = pd.read_csv(path, sep="\t", dtype=str, keep_default_na=False, comment="#")
    table.columns = [c.strip() for c in table.columns]
    schema = load_schema(schema_path)
    allowed = set(schema["properties"])
    missing = [c for c in schema.get("required", []) if c not in table.columns]
    if missing:
        raise ConfigError(
            f"clip table {path}: missing column(s) {', '.join(missing)}; the header must be "
            f"tab-separated and name at least: {', '.join(schema['required'])}."
        )
    unknown = [c for c in table.columns if c not in allowed]
    if unknown:
        raise ConfigError(
            f"clip table {path}: unknown column(s) {', '.join(unknown)}; allowed: "
            f"{', '.join(sorted(allowed))} (is the file tab-separated?)."
        )
    if table.empty:
        raise ConfigError(f"clip table {path} has no rows: add one line per clip.")
    dup = table["clip"][table["clip"].duplicated()].tolist()
    if dup:
        raise ConfigError(f"clip table {path}: duplicate clip id(s) {', '.join(dup)}.")
    validator = jsonschema.Draft202012Validator(schema)
    for i, row in enumerate(table.to_dict(orient="records"), start=2):
        record = {k: v for k, v in row.items() if not (k != "clip" and k != "video" and v == "")}
        for err in validator.iter_errors(record):
            raise ConfigError(f"clip table {path}, line {i}: {_describe(err, schema, 'row')}")
    if "audio" not in table.columns:
        table["audio"] = ""
    if root is not None:
        for col in ("video", "audio", "truth"):
            if col in table.columns:
                table[col] = [
                    str(Path(root) / v) if v and not Path(v).is_absolute() else v
                    for v in table[col]
                ]
    return table.set_index("clip", drop=False)
