"""The documentation matches the code: the API reference is freshly generated, and the
relative links of README.md and docs/ point at files that exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
pytestmark = pytest.mark.skipif(not DOCS.is_dir(),
                                reason="docs/ is in the repository, not in the wheel")


def test_api_reference_is_fresh() -> None:
    from dispbench.harness.tools import apiref

    assert (DOCS / "api.md").read_text() == apiref.render(), (
        "docs/api.md is stale: run python -m dispbench.harness.tools.apiref")


@pytest.mark.parametrize("doc", sorted([ROOT / "README.md", *DOCS.glob("*.md")]),
                         ids=lambda p: p.name)
def test_relative_links_resolve(doc: Path) -> None:
    missing = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text()):
        if "://" in target or target.startswith("mailto:"):
            continue
        if not (doc.parent / target).exists():
            missing.append(target)
    assert not missing, f"{doc.name} links to missing files: {missing}"


def _blocks(text: str) -> list[tuple[str, str]]:
    """The ```python and ```sh blocks of a page, in order."""
    return re.findall(r"```(python|sh)\n(.*?)```", text, re.S)


@pytest.mark.slow  # about a minute on a quiet 2-core machine: run in CI, not in `make test`
@pytest.mark.skipif(not (DOCS / "tutorial.md").is_file(), reason="no tutorial")
def test_tutorial_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """docs/tutorial.md: every block, in order, in an empty folder (shell blocks in bash with
    this interpreter's scripts first on PATH, Python blocks in one namespace)."""
    import os
    import subprocess
    import sys

    blocks = _blocks((DOCS / "tutorial.md").read_text())
    assert [k for k, _ in blocks].count("sh") >= 3 and len(blocks) >= 6
    env = {**os.environ, "DISPBENCH_CACHE": str(tmp_path / "cache"),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DISPBENCH_CACHE", env["DISPBENCH_CACHE"])
    namespace: dict[str, object] = {}
    for i, (kind, code) in enumerate(blocks):
        if kind == "python":
            exec(compile(code, f"tutorial block {i}", "exec"), namespace)
            continue
        r = subprocess.run(["bash", "-euo", "pipefail", "-c", code], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"tutorial block {i} failed:\n{code}\n{r.stdout}\n{r.stderr}"
    assert (tmp_path / "torus-results" / "figures").is_dir()
