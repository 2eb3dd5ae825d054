"""The leak benchmark's machinery (harness/leaks.py): rows resume chunk by chunk, the table
is written, unbuildable rows say so. The benchmark itself is run by ``dispbench leaks``."""

from __future__ import annotations

import json

import numpy as np
from tqdm import tqdm

from dispbench.harness import leaks
from dispbench.methods.pretess import method as pretess_method


def test_rows_resume_and_the_table_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(leaks, "CHUNK", 500)
    out = tmp_path / "leaks"
    out.mkdir()
    with tqdm(disable=True) as bar:
        row = leaks.run_row("icosphere", 4, "direct", 1000, 1, out, bar)
        assert row["rays"] == 1000 and row["chunks"] == 2 and row["misses"] == 0
        # A longer request resumes after the two chunks done, with the same first chunks.
        row = leaks.run_row("icosphere", 4, "direct", 1500, 1, out, bar)
        assert row["rays"] == 1500 and row["chunks"] == 3
        v = leaks.run_row("icosphere", 23, "pretess", 10**6, 1, out, bar, "vertices")
        assert v["rays"] == v["target"] == 5292
    # Chunk k always holds the same rays.
    a = leaks._chunk_rays(np.zeros(3), 1, 10)[1]
    np.testing.assert_array_equal(a, leaks._chunk_rays(np.zeros(3), 1, 10)[1])
    leaks.write_table(out, tmp_path / "leaks.md")
    text = (tmp_path / "leaks.md").read_text()
    assert "| uniform | icosphere | 4 | direct | 1,500 | 0 | ok |" in text
    assert leaks.code_fingerprint("direct") in text
    assert "| vertices | icosphere | 23 | pretess | 5,292 |" in text
    saved = json.loads((out / "icosphere-N4-direct.json").read_text())
    assert saved["chunks"] == 3


def test_memory_guard_becomes_a_row(tmp_path, monkeypatch):
    monkeypatch.setattr(pretess_method, "available_bytes", lambda: 1000)
    with tqdm(disable=True) as bar:
        row = leaks.run_row("icosphere", 37, "pretess", 100, 1, tmp_path, bar)
    assert row["status"] == "refused" and "memory guard" in row["reason"]


def test_a_row_traced_by_other_code_is_started_again(tmp_path, monkeypatch):
    monkeypatch.setattr(leaks, "CHUNK", 200)
    with tqdm(disable=True) as bar:
        row = leaks.run_row("icosphere", 4, "direct", 200, 1, tmp_path, bar)
    assert row["code"] == leaks.code_fingerprint("direct")
    path = tmp_path / "icosphere-N4-direct.json"
    stale = {**json.loads(path.read_text()), "code": "000000000000", "misses": 7}
    path.write_text(json.dumps(stale))
    with tqdm(disable=True) as bar:
        row = leaks.run_row("icosphere", 4, "direct", 200, 1, tmp_path, bar)
    # Retraced from chunk 0 by this code: the stale misses are gone, not topped up.
    assert row["code"] == leaks.code_fingerprint("direct")
    assert row["misses"] == 0 and row["rays"] == 200 and row["chunks"] == 1


def test_fingerprints_are_per_method():
    # Each method's rows hang on its own code (and the shared floor), not on the others'.
    prints = {m: leaks.code_fingerprint(m) for m in leaks.default_methods()}
    assert len(set(prints.values())) == len(prints)
    assert leaks.code_fingerprint("direct", "vertices") != prints["direct"]
    assert leaks.code_fingerprint("pretess", "vertices") == prints["pretess"]


def test_the_families_of_one_row_share_its_build(tmp_path, monkeypatch):
    # Both families' rows of one (scene, N, method) are answered by one prepare, and say so.
    from dispbench.methods.direct.method import Direct

    calls = []
    real = Direct.prepare
    monkeypatch.setattr(Direct, "prepare", lambda self, sc: (calls.append(1), real(self, sc))[1])
    built: dict = {}
    with tqdm(disable=True) as bar:
        u = leaks.run_row("icosphere", 4, "direct", 300, 1, tmp_path, bar, "uniform", built)
        v = leaks.run_row("icosphere", 4, "direct", 300, 1, tmp_path, bar, "vertices", built)
        assert len(calls) == 1 and u["build_s"] == v["build_s"] > 0
        leaks.run_row("icosphere", 5, "direct", 300, 1, tmp_path, bar, "uniform", built)
    assert len(calls) == 2 and len(built) == 1  # the previous build is let go
