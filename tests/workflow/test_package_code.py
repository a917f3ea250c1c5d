"""workflow/rules/package_code.smk: which package modules an adapter can import (read from the
sources), and the hash each rule's params carry, so that a changed module reruns the jobs that
can import it. It is plain Python, run here as it is, outside Snakemake."""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from conftest import REPO

SCRIPTS = REPO / "workflow" / "scripts"


@pytest.fixture(scope="module")
def code() -> SimpleNamespace:
    namespace: dict = {}
    source = REPO / "workflow" / "rules" / "package_code.smk"
    exec(compile(source.read_text(), str(source), "exec"), namespace)
    return SimpleNamespace(**{k: v for k, v in namespace.items() if not k.startswith("__")})


@pytest.fixture(scope="module")
def package(code) -> SimpleNamespace:
    spec = importlib.util.find_spec("facedyn")
    return code.read_package(Path(next(iter(spec.submodule_search_locations))))


MODULES = {m: "" for m in ("f", "f.a", "f.a.x", "f.a.y", "f.b", "f.b.z", "f.c")}


@pytest.mark.parametrize(
    ("text", "package", "found"),
    [
        ("import f.a.x as q, f.c  # f.b\n", "", {"f", "f.a", "f.a.x", "f.c"}),
        ("from f.a import x, y as w\n", "", {"f", "f.a", "f.a.x", "f.a.y"}),
        ("from f.b import (\n    z,  # the (only) one\n    name,\n)\n", "", {"f", "f.b", "f.b.z"}),
        ("def f():\n    from .y import g\n", "f.a", {"f", "f.a", "f.a.y"}),
        ("from . import x\nfrom ..b import z\n", "f.a", {"f", "f.a", "f.a.x", "f.b", "f.b.z"}),
        ("from .. import c\n", "f.a", {"f", "f.c"}),
        ('ALIASES = {"old.Name": "facedyn.b.z.Klass"}\n', "", {"facedyn", "facedyn.b.z"}),
        ('"""Docs: import f.c is in text, not code."""\nimport numpy\n', "", set()),
        ("from f.a import *\n", "", {"f", "f.a"}),
    ],
)
def test_imported_modules(code, text, package, found):
    modules = {**MODULES, "facedyn": "", "facedyn.b.z": ""}  # a string names facedyn's only
    assert code.imported_modules(text, package, modules) == found


#: Run in one interpreter that has not imported facedyn: each adapter's top-level imports
#: (argv: a JSON list of [name, import lines]) with no facedyn module loaded before them,
#: printing {name: the facedyn modules they loaded}. Third-party modules stay loaded between
#: adapters (whether numpy was imported before does not change what facedyn imports), so
#: the heavy libraries are imported once, not once an adapter.
_PROBE = """
import json, sys
out = {}
for name, lines in json.loads(sys.argv[1]):
    for m in [m for m in sys.modules if m == "facedyn" or m.startswith("facedyn.")]:
        del sys.modules[m]
    exec(lines, {})
    out[name] = sorted(m for m in sys.modules if m == "facedyn" or m.startswith("facedyn."))
print(json.dumps(out))
"""


def test_every_module_an_adapter_imports_is_in_its_hash(code, package):
    """What the adapter's imports load (the facedyn modules in sys.modules after them, with
    none loaded before) is a part of what the hash covers (imports in functions and class
    paths are there too)."""
    scripts = sorted(SCRIPTS.glob("*.py"))
    probes = []
    for script in scripts:
        tree = ast.parse(script.read_text())
        imports = [ast.unparse(n) for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
        probes.append([script.name, "\n".join(imports)])
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(probes)],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    loaded_by = json.loads(out.stdout.strip().splitlines()[-1])
    assert sorted(loaded_by) == [s.name for s in scripts]
    for script in scripts:
        loaded = set(loaded_by[script.name])
        reachable = code.reachable(package, script.read_text())
        assert loaded, script.name
        assert loaded <= reachable, (script.name, sorted(loaded - reachable))


def _mini_package(root: Path) -> Path:
    pkg = root / "facedyn"
    for rel, text in {
        "__init__.py": "",
        "a.py": "from facedyn import b\n",
        "b.py": "X = 1\n",
        "c.py": "import numpy\n",
    }.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    return pkg


def test_the_hash_follows_the_modules_the_adapter_can_import(code, tmp_path):
    pkg = _mini_package(tmp_path)
    adapter = "from facedyn.a import thing\n"

    def digest():
        return code.code_hash("x.py", adapter, code.read_package(pkg))

    first = digest()
    assert first.startswith("x.py and 3 facedyn modules: ")  # facedyn, facedyn.a, facedyn.b
    (pkg / "c.py").write_text("import numpy  # changed, but nothing imports c\n")
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0")
    (pkg / ".a.py.swp").write_bytes(b"\0")
    assert digest() == first
    (pkg / "b.py").write_text("X = 2\n")
    second = digest()
    assert second != first
    (pkg / "schema.yaml").write_text("a: 1\n")  # package data counts for every rule
    assert digest() not in (first, second)
    # the same sources in another folder: the same hash (paths inside the package only)
    other = _mini_package(tmp_path / "elsewhere")
    (other / "b.py").write_text("X = 2\n")
    (other / "schema.yaml").write_text("a: 1\n")
    assert code.code_hash("x.py", adapter, code.read_package(other)) == digest()
    assert code.code_hash("x.py", adapter + "# edited\n", code.read_package(other)) != digest()


def test_without_the_package_the_hash_says_so(code):
    assert code.code_hash("x.py", "import facedyn\n", None).endswith(
        "(facedyn not found when parsing)"
    )
