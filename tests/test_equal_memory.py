"""harness/tools/equal_memory.py on a tiny case (bumpy at 32x24, two budgets, levels up to 8):
the budget rule against the methods' own memory models, the reference's own error, a method
at the reference's levels, and the images it saves. No timed assertions."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

import dispbench as db
from dispbench.harness.tools import equal_memory as em

MIB = 2 ** 20
BUDGETS = (0.05, 1.0)   # MiB: below and above what pretess at level 8 holds on bumpy
METHODS = ("direct", "hier", "hierstore", "pretess")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, str]]]:
    out = tmp_path_factory.mktemp("em") / "equal_memory.md"
    # max-micro 1,280 = 20 faces x 8^2: uniform levels 1, 2, 4, 8; the reference at twice the
    # finer of 8 and each face's screen level at 32x24 (checked below).
    assert em.main(["--out", str(out), "--scenes", "bumpy", "--width", "32", "--height", "24",
                    "--budgets-mib", ",".join(map(str, BUDGETS)), "--max-micro", "1280",
                    "--image-budgets-mib", str(BUDGETS[0]), "--threads", "1"]) == 0
    with open(out.with_suffix(".csv"), newline="") as fh:
        return out, list(csv.DictReader(fh))


def test_rows_and_reference(run: tuple[Path, list[dict[str, str]]]) -> None:
    out, rows = run
    assert out.read_text().startswith("# Image error at equal memory")
    ref = [r for r in rows if r["strategy"] == "reference"]
    from dispbench.datasets.screen import screen_levels

    top = max(8, int(screen_levels(db.scene("bumpy"), size=(32, 24)).max()))
    assert len(ref) == 1 and ref[0]["method"] == "direct"
    assert int(ref[0]["max_level"]) == 2 * top
    for k in ("depth_rmse", "depth_p99", "shade_rmse", "shade_p99", "mismatch", "flip"):
        assert float(ref[0][k]) == 0.0, k
    cand = [r for r in rows if r["strategy"] != "reference"]
    # Every method fits both budgets with some uniform level (level 1 is tiny).
    for m in METHODS:
        for b in BUDGETS:
            assert any(r["method"] == m and float(r["budget_mib"]) == b
                       and r["strategy"] == "uniform" for r in cand), (m, b)
    for r in cand:
        assert 0 <= float(r["shade_rmse"]) <= 1 and 0 <= float(r["shade_p99"]) <= 1
        assert 0 <= float(r["mismatch"]) <= 1 and 0 <= float(r["flip"]) <= 1
        assert all(float(r[k]) >= 0 for k in ("depth_rmse", "depth_p99", "shade_rmse"))


def test_the_chosen_level_is_the_finest_whose_model_fits(
        run: tuple[Path, list[dict[str, str]]]) -> None:
    """Recomputed here from the methods' own models: the chosen uniform level's model fits
    the budget, the next level's does not (or it is the last level tried); the measured bytes
    agree with ``fits``, and every row says it fits (the models are upper bounds here)."""
    _, rows = run
    sc = db.scene("bumpy")
    base: dict[str, int] = {}
    for m in METHODS:
        probe = db.method(m, N=1, threads=1)
        probe.prepare(sc)
        base[m] = int(probe.memory_bytes())
    for r in rows:
        if r["strategy"] != "uniform":
            continue
        budget = float(r["budget_mib"]) * MIB
        assert float(r["model_bytes"]) <= budget
        assert (r["fits"] == "True") == (int(r["measured_bytes"]) <= budget)
        assert r["fits"] == "True", r
        N = int(r["N"])
        if N < 8:
            lv = np.full(sc.num_faces, 2 * N, np.int32)
            nxt, _ = em.model_bytes(db.method(r["method"], N=lv, threads=1), lv,
                                    base[r["method"]])
            assert nxt is None or nxt > budget, r
    # The small budget holds less than the large one: some method's level differs.
    by = {(r["method"], float(r["budget_mib"])): int(r["N"]) for r in rows
          if r["strategy"] == "uniform"}
    assert all(by[m, BUDGETS[0]] <= by[m, BUDGETS[1]] for m in METHODS)
    assert by["pretess", BUDGETS[0]] < by["pretess", BUDGETS[1]]


def test_a_method_at_the_references_levels_has_no_error(tmp_path: Path) -> None:
    """With --ref-factor 1 the reference is direct at the finest uniform level: direct there
    is the reference bitwise (error 0), hier and hierstore (the same micro-surface in double)
    within rounding, pretess (Embree, float32) within its documented agreement."""
    out = tmp_path / "em.md"
    em.main(["--out", str(out), "--scenes", "bumpy", "--width", "32", "--height", "24",
             "--budgets-mib", "1", "--max-micro", "1280", "--ref-factor", "1", "--no-screen",
             "--image-budgets-mib", "1", "--threads", "1"])
    with open(out.with_suffix(".csv"), newline="") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh) if r["strategy"] == "uniform"}
    assert {m: rows[m]["N"] for m in METHODS} == {m: "8" for m in METHODS}
    assert float(rows["direct"]["depth_rmse"]) == 0 and float(rows["direct"]["shade_rmse"]) == 0
    assert float(rows["direct"]["flip"]) == 0
    for m in ("hier", "hierstore"):
        assert float(rows[m]["depth_p99"]) < 1e-9 and float(rows[m]["shade_p99"]) < 1e-6, m
        assert float(rows[m]["mismatch"]) == 0, m
    assert float(rows["pretess"]["depth_p99"]) < 1e-5
    assert float(rows["pretess"]["mismatch"]) < 0.01


def test_images(run: tuple[Path, list[dict[str, str]]]) -> None:
    out, rows = run
    named = [r for r in rows if r["image"]]
    # The reference, and pretess and hierstore (the default image methods) at the small budget.
    assert {(r["method"], r["strategy"]) for r in named} == {
        ("direct", "reference"), ("pretess", "uniform"), ("hierstore", "uniform")}
    for r in named:
        img = mpimg.imread(out.parent / r["image"])
        assert img.shape[:2] == (24, 32)
        assert img.std() > 0.01   # a bumpy sphere, not a blank image


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="--budgets-mib"):
        em.main(["--budgets-mib", "0,1"])
    with pytest.raises(ValueError, match="--size"):
        em.main(["--size", "bumpy=32by24"])


def test_the_reference_is_finer_than_every_candidate_on_every_face() -> None:
    """Twice the finest level a candidate uses on each face (the screen level where it is finer
    than the finest uniform one): a reference at the screen levels themselves gave the screen
    strategy an error of 0 by construction (the terrain). Where the cap stops it at a
    candidate's own level, the face is counted."""
    scr = np.array([1, 8, 40, 600, 5000])
    lv, capped = em.reference_levels(5, 16, scr, 2, 8192)
    assert lv.tolist() == [32, 32, 80, 1200, 8192] and capped == 0
    assert (lv > np.maximum(scr, 16)).all()
    lv, capped = em.reference_levels(5, 16, scr, 2, 1000)
    assert lv.tolist() == [32, 32, 80, 1000, 1000] and capped == 1
    lv, capped = em.reference_levels(3, 64, None, 2, 8192)
    assert lv.tolist() == [128] * 3 and capped == 0
