"""What the bench scripts import exists and is declared.

- Every name a bench script imports from facedyn exists (a refactor that removes one breaks the
  script only when someone runs it, often much later: bench/live.py imported a removed helper).
- Every other module it imports comes from the standard library, from a helper file of this
  repository, or from a distribution that ``pip install .`` (``[project].dependencies``) or
  ``make bench-install`` (the ``bench`` extra and ``requirements-bench.lock``) installs: a bench
  script that needs an undeclared package fails on a fresh clone.
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"
SCRIPTS = sorted(BENCH.glob("*.py"))
#: Folders whose modules a bench script imports after putting them on sys.path.
HELPERS = (BENCH, REPO / "tests", REPO / "tests" / "workflow")
#: Import names of bench-lock distributions whose name differs, for when they are not installed
#: (importlib.metadata only knows installed ones).
NOT_INSTALLED = {"dlib": "dlib-bin"}


def _canonical(name: str) -> str:
    """A distribution name as PEP 503 compares it."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(spec: str) -> str:
    return _canonical(re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", spec.strip()).group(0))


def declared_distributions() -> set[str]:
    """The distributions the core package and ``make bench-install`` install."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    specs = [*project["dependencies"], *project["optional-dependencies"]["bench"]]
    lock = (REPO / "requirements-bench.lock").read_text().splitlines()
    specs += [line for line in lock if line.strip() and not line.lstrip().startswith("#")]
    return {_requirement_name(s) for s in specs}


def imports(path: Path) -> list[ast.Import | ast.ImportFrom]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]


def facedyn_imports(path: Path) -> list[tuple[str, str | None]]:
    """``(module, name)`` of every ``from facedyn... import name`` and ``(module, None)`` of
    every ``import facedyn...``."""
    out: list[tuple[str, str | None]] = []
    for node in imports(path):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.split(".")[0] == "facedyn":
                out += [(node.module, alias.name) for alias in node.names]
        else:
            out += [(a.name, None) for a in node.names if a.name.split(".")[0] == "facedyn"]
    return out


def top_level_imports(path: Path) -> set[str]:
    """The first component of every absolute import."""
    names = set()
    for node in imports(path):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        else:
            names |= {a.name.split(".")[0] for a in node.names}
    return names


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_bench_script_imports_resolve(script: Path) -> None:
    missing = []
    for module, name in facedyn_imports(script):
        try:
            mod = importlib.import_module(module)
        except ImportError:
            missing.append(module)
            continue
        if name is not None and not hasattr(mod, name):
            try:
                importlib.import_module(f"{module}.{name}")
            except ImportError:
                missing.append(f"{module}.{name}")
    assert not missing, f"{script.name} imports names that do not exist: {missing}"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_bench_script_imports_only_declared_packages(script: Path) -> None:
    declared = declared_distributions()
    installed = importlib.metadata.packages_distributions()
    undeclared = []
    for name in sorted(top_level_imports(script)):
        if name in sys.stdlib_module_names or name == "facedyn":
            continue
        if any((folder / f"{name}.py").is_file() for folder in HELPERS):
            continue  # a helper of this repository (the script puts its folder on sys.path)
        dists = installed.get(name) or [NOT_INSTALLED.get(name, name)]
        if not any(_canonical(d) in declared for d in dists):
            undeclared.append(f"{name} (from {', '.join(dists)})")
    assert not undeclared, (
        f"{script.name} imports {undeclared}, which neither pyproject.toml's dependencies nor "
        "make bench-install (the bench extra, requirements-bench.lock) provide: declare it there "
        "or drop the import"
    )
