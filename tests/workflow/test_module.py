"""The workflow is reusable: it parses without importing facedyn (validation is
snakemake.utils.validate against workflow/schemas) and works as a Snakemake `module` of another
workflow, whose config it takes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml
from conftest import write_tiny_config

REPO = Path(__file__).resolve().parents[2]
#: Snakemake's command line with ``import facedyn`` made to fail in the parsing process.
NO_FACEDYN = (
    "import sys; sys.modules['facedyn'] = None; "
    "from snakemake.cli import main; sys.argv[0] = 'snakemake'; main()"
)


def _snakemake(work: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", NO_FACEDYN, *args],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_workflow_parses_without_the_package(tmp_path):
    config = write_tiny_config(tmp_path)
    out = _snakemake(tmp_path, "-s", str(REPO / "Snakefile"), "--configfile", str(config), "-n")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "rule fit" in out.stdout + out.stderr


def test_workflow_runs_as_a_module_with_the_outer_config(tmp_path):
    config = write_tiny_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg["demo"]["seconds"] = 1
    config.write_text(yaml.safe_dump(cfg))
    (tmp_path / "Snakefile").write_text(
        f'configfile: "{config}"\n\n\n'
        f'module facedyn:\n    snakefile:\n        "{REPO / "Snakefile"}"\n'
        "    config:\n        config\n\n\n"
        "use rule * from facedyn as facedyn_*\n"
    )
    out = _snakemake(tmp_path, "-n", "--cores", "1")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "facedyn_fit" in out.stdout + out.stderr
    # one real job through the module: the demo clip (its adapter, workflow/scripts/demo_clip.py)
    out = _snakemake(tmp_path, "--cores", "1", "data/demo/demo.mp4")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "data/demo/demo.mp4").stat().st_size > 0
