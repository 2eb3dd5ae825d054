"""docs/plugins.md's code blocks run as written, and its plug-in passes every check."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dispbench.methods import registry
from dispbench.testing import CHECKS

DOC = Path(__file__).resolve().parent.parent / "docs" / "plugins.md"


@pytest.mark.skipif(not DOC.exists(), reason="docs/ is not beside the tests (the wheel-install "
                    "CI run copies only tests/)")
def test_the_plugin_recipe_runs_and_passes_the_kit(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 2
    env: dict = {}
    try:
        for block in blocks:
            exec(compile(block, str(DOC), "exec"), env)
        out = capsys.readouterr().out.splitlines()
        assert out[0].startswith("[ True  True  True  True]"), out  # rays from the centre hit
        assert out[-1] == str(list(CHECKS)), out
    finally:
        if "flatnumpy" in registry.names():
            registry.unregister("flatnumpy")
