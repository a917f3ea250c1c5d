# What a rule's jobs run of facedyn, as one string for the rule's params (no rules here).
# Snakemake reruns a job when its params change (the rerun trigger "params", on by default),
# but it cannot see a change inside facedyn. So each rule that calls the package has
# `params: code=package_code("<its adapter>.py")` (common.smk): a hash of the adapter
# (workflow/scripts/) and of every facedyn module the adapter can import, directly or through
# other modules, found by reading the sources (nothing is imported): every import statement,
# in functions too, and every module a string names (the model file's class paths, imported
# when a model loads). A change in one of them reruns the jobs that run it, and only those;
# a comment is a change too. The package's data files count for every rule.
# Plain Python on paths and strings: tests/workflow/test_package_code.py runs it as it is.
import hashlib
import re
from pathlib import Path
from types import SimpleNamespace

_IMPORT = re.compile(
    r"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)|import[ \t]+([^\n]*))",
    re.M,
)
_COMMENT = re.compile(r"#[^\n]*")
_MODULE_STRING = re.compile(r"[\"'](facedyn(?:\.\w+)+)[\"']")
# files in the package folder that are no part of it: bytecode, hidden files, editor backups
_NOT_SOURCE = re.compile(r"\.py[co]$|^\.|~$")


def imported_modules(text, package, modules):
    """The names of ``modules`` that the Python source ``text`` can import, ``package``
    being where its relative imports start: every prefix of every dotted name it imports
    (importing a.b.c runs a, a.b and a.b.c) or names in a string."""
    names = set(_MODULE_STRING.findall(text))
    for m in _IMPORT.finditer(_COMMENT.sub("", text)):
        base, items, plain = m.groups()
        if plain is not None:  # import a.b as c, d
            names.update(n.split(" as ")[0].strip() for n in plain.split(","))
            continue
        level = len(base) - len(base.lstrip("."))
        if level:  # from . import x, from ..a import x
            up = package.split(".")[: len(package.split(".")) - level + 1]
            base = ".".join(up + ([base[level:]] if base[level:] else []))
        names.add(base)  # from a import b: b is a module of a, or a name in it
        for item in items.strip("()").replace("\n", ",").split(","):
            if item.strip():
                names.add(f"{base}.{item.split(' as ')[0].strip()}")
    parts = [n.split(".") for n in names]
    return {".".join(p[:i]) for p in parts for i in range(1, len(p) + 1)} & set(modules)


def read_package(root, name="facedyn"):
    """The package in folder ``root``: its modules by dotted name (their paths inside
    ``root``), the hash of each file, each module's imports and the data files."""
    modules, texts, hashes = {}, {}, {}
    for p in sorted(Path(root).rglob("*")):
        rel = p.relative_to(root)
        if not p.is_file() or "__pycache__" in rel.parts or _NOT_SOURCE.search(p.name):
            continue
        data = p.read_bytes()
        hashes[rel.as_posix()] = hashlib.sha256(data).digest()
        if p.suffix == ".py":
            parts = [name, *rel.with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            dotted = ".".join(parts[:-1] if is_package else parts)
            modules[dotted] = rel.as_posix()
            # where its relative imports start: itself (a package) or its package
            texts[dotted] = (data.decode("utf-8"), ".".join(parts[: len(parts) - 1 + is_package]))
    return SimpleNamespace(
        modules=modules,
        hashes=hashes,
        imports={m: imported_modules(t, start, modules) for m, (t, start) in texts.items()},
        data=sorted(set(hashes) - set(modules.values())),
    )


def reachable(package, text):
    """The modules of ``package`` (read_package) that the source ``text`` can import, directly
    or through other modules."""
    seen, todo = set(), imported_modules(text, "", package.modules)
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo |= package.imports[name]
    return seen


def code_hash(script, adapter, package):
    """One string for the code the adapter ``script`` (its source ``adapter``) runs: its name,
    the number of modules of ``package`` it can import and a hash of the adapter, of those
    modules (paths and bytes) and of the package's data files."""
    digest = hashlib.sha256(adapter.encode())
    if package is None:
        return f"{script} {digest.hexdigest()[:16]} (facedyn not found when parsing)"
    seen = reachable(package, adapter)
    for rel in sorted(package.modules[m] for m in seen) + package.data:
        for part in (rel.encode(), b"\0", package.hashes[rel]):
            digest.update(part)
    return f"{script} and {len(seen)} facedyn modules: {digest.hexdigest()[:16]}"
