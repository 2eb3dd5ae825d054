"""Metrics, the analytic reference, the results table and the crossover logic, on hand-made
inputs (no tracing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dispbench.datasets import Rays
from dispbench.harness import metrics, results, tables
from dispbench.harness.references import sphere_hits

INF = np.inf


def _normals(*rows):
    return np.asarray(rows, np.float64)


def test_accuracy_counts_and_errors():
    # ray 0: both hit, t off by 0.1, normal off by 90 deg; ray 1: false miss;
    # ray 2: false hit; ray 3: both hit exactly.
    ref_t = np.array([1.0, 2.0, INF, 3.0])
    t = np.array([1.1, INF, 5.0, 3.0])
    ref_n = _normals([0, 0, 1], [0, 0, 1], [0, 0, 0], [1, 0, 0])
    n = _normals([1, 0, 0], [0, 0, 0], [0, 1, 0], [1, 0, 0])
    d = np.tile([0.0, 0.0, 1.0], (4, 1))
    m = metrics.accuracy(t, n, ref_t, ref_n, d, scene_size=2.0)
    assert m["hit_agreement"] == pytest.approx(0.5)
    assert m["false_hits"] == pytest.approx(0.25)
    assert m["false_misses"] == pytest.approx(0.25)
    assert m["n_common_hits"] == 2
    assert m["t_err_max"] == pytest.approx(0.05)     # 0.1 / scene size 2
    assert m["t_err_p50"] == pytest.approx(0.025)    # median of (0.05, 0)
    assert m["normal_err_p50_deg"] == pytest.approx(45.0)
    assert m["normal_err_p99_deg"] == pytest.approx(0.99 * 90.0)


def test_t_error_is_a_distance_for_non_unit_directions():
    ref_t, t = np.array([1.0]), np.array([1.5])
    nrm = _normals([0, 0, 1])
    d = np.array([[0.0, 0.0, 4.0]])  # |d| = 4: 0.5 in t is a distance of 2
    m = metrics.accuracy(t, nrm, ref_t, nrm, d, scene_size=1.0)
    assert m["t_err_max"] == pytest.approx(2.0)


def test_flipped_normal_is_180_degrees_and_unnormalised_is_fine():
    a = _normals([0, 0, 2], [0, 3, 0])
    b = _normals([0, 0, -1], [0, 1, 0])
    np.testing.assert_allclose(metrics.normal_angles_deg(a, b), [180.0, 0.0], atol=1e-6)


def test_no_common_hits_gives_nan_errors_not_zero():
    m = metrics.accuracy(np.array([INF]), _normals([0, 0, 0]), np.array([1.0]),
                         _normals([0, 0, 1]), _normals([0, 0, 1]), 1.0)
    assert m["false_misses"] == 1.0 and m["n_common_hits"] == 0
    assert np.isnan(m["t_err_p99"]) and np.isnan(m["normal_err_p50_deg"])


def test_accuracy_rejects_bad_input():
    with pytest.raises(ValueError, match="t: shape"):
        metrics.accuracy(np.zeros(2), np.zeros((2, 3)), np.zeros(3), np.zeros((3, 3)),
                         np.ones((2, 3)), 1.0)
    with pytest.raises(ValueError, match="scene_size"):
        metrics.accuracy(np.zeros(1), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 3)),
                         np.ones((1, 3)), 0.0)


def test_counter_means_and_pairwise():
    assert metrics.counter_means({"cells": np.array([1, 2, 3, 6])}) == {"mean_cells": 3.0}
    a = {"t": np.array([1.0, 2.0, INF]), "prim": np.array([0, 1, -1]),
         "normal": _normals([0, 0, 1], [0, 0, 1], [0, 0, 0])}
    b = {"t": np.array([1.0, 2.0, INF]), "prim": np.array([0, 2, -1]),
         "normal": _normals([0, 0, 1], [0, 0, 1], [0, 0, 0])}
    p = metrics.pairwise(a, b, np.tile([1.0, 0, 0], (3, 1)), 1.0)
    assert p["hit_agreement"] == 1.0 and p["same_prim"] == 0.5 and p["t_diff_max"] == 0.0


def test_sphere_hits_outside_inside_and_t_range():
    o = np.array([[0.0, 0.0, -3.0], [0.0, 0.0, 0.0], [0.0, 0.0, -3.0], [0.0, 2.0, -3.0],
                  [0.0, 0.0, -3.0]])
    d = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0],
                  [0.0, 0.0, 1.0]])
    # ray 2 starts past the near root (t_min = 2.5): it hits the far side at t = 4;
    # ray 4 stops before the sphere (t_max = 1).
    rays = Rays.make(o, d, t_min=[0, 0, 2.5, 0, 0], t_max=[INF, INF, INF, INF, 1.0])
    t, n = sphere_hits(rays, (0, 0, 0), 1.0)
    np.testing.assert_allclose(t[:3], [1.0, 1.0, 4.0])
    assert np.isinf(t[3]) and np.isinf(t[4])
    np.testing.assert_allclose(n[:3], [[0, 0, -1], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert not n[3:].any()


def test_fmt_fixed_significant_digits():
    assert results.fmt(0.123456789) == "0.1235"
    assert results.fmt(123456.7) == "1.235e+05"
    assert results.fmt(float("nan")) == "" and results.fmt(None) == ""
    assert results.fmt(3) == "3" and results.fmt(2.0) == "2"


def test_upsert_replaces_by_key_sorts_and_leaves_no_temp(tmp_path):
    p = tmp_path / "runs.csv"
    base = {"method": "direct", "scene": "icosphere", "rayset": "primary", "status": "ok"}
    results.upsert(p, {**base, "run_key": "b", "knob_value": 16, "mrays_per_s": 1.0})
    results.upsert(p, {**base, "run_key": "a", "knob_value": 4, "mrays_per_s": 2.0})
    results.upsert(p, {**base, "run_key": "b", "knob_value": 16, "mrays_per_s": 3.0})
    rows = results.read_rows(p)
    assert [r["run_key"] for r in rows] == ["a", "b"]  # sorted by N numerically
    assert rows[1]["mrays_per_s"] == "3"
    assert list(rows[0]) == results.columns_for(rows)
    assert [f.name for f in tmp_path.iterdir()] == ["runs.csv"]
    assert results.finished_keys(p) == {"a", "b"}


def _frame(rows):
    df = pd.DataFrame(rows)
    df["knob_value_num"] = pd.to_numeric(df["knob_value"], errors="coerce")
    df["scene_label"] = df["scene"]
    df["rayset_label"] = df["rayset"]
    df["method_label"] = df["method"]
    return df


def _timed(method, n, median, spread=0.05, **kw):
    """An ok row on 10^4 rays with hits, its repeats within +-spread of the median."""
    return {"method": method, "knob_value": str(n), "status": "ok", "trace_s_median": median,
            "trace_s_min": median * (1 - spread), "trace_s_max": median * (1 + spread),
            "repeats": 5, "n_rays": 10_000, "n_common_hits": 5000, "scene": "s",
            "rayset": "primary", "threads": 1, **kw}


def test_crossover_and_out_of_memory():
    rows = []
    # pretess is 2x faster at N=1, equal at 4, then slower; it refuses N=1024.
    for n, td, tp in [(1, 2.0, 1.0), (4, 1.0, 1.0), (16, 1.0, 2.0), (64, 1.0, 4.0)]:
        rows += [_timed("direct", n, td), _timed("pretess", n, tp)]
    rows.append(_timed("direct", 1024, 9.0))
    rows.append({**_timed("pretess", 1024, float("nan")), "status": "out of memory"})
    (c,) = tables.crossover_rows(_frame(rows))
    assert c["crossover"] == "16"
    assert c["oom"] == "1024" and c["max_fit"] == "64"
    assert c["ratio"]["64"] == pytest.approx(4.0)
    assert "N >= 16" in tables.crossover_table(_frame(rows))
    s = tables.speed_sentence(c)
    assert s == ("direct measurably faster from N = 16; pretess measurably faster at N = 1; "
                 "no measurable difference at N = 4; pretess out of memory from N = 1024")


@pytest.mark.parametrize("change, why", [
    ({"n_common_hits": 0}, "no ray hit"),          # rays that hit nothing measure nothing
    ({"n_rays": 576}, "fewer than 10,000 rays"),
    ({"repeats": 1}, "a single repeat"),
    ({"trace_s_max": float("nan")}, "spread of repeats not recorded"),
])
def test_no_speed_claim_without_evidence(change, why):
    a = pd.Series(_timed("direct", 16, 1.0, scene_label="s", rayset_label="p"))
    b = pd.Series(_timed("pretess", 16, 3.0, scene_label="s", rayset_label="p"))
    assert tables.speed_verdict(a, b) == (tables.FIRST, "repeat ranges apart")
    kind, reason = tables.speed_verdict(pd.Series({**a.to_dict(), **change}), b)
    assert kind is tables.NO_CLAIM and why in reason


def test_overlapping_repeats_are_no_measurable_difference():
    a = pd.Series(_timed("direct", 16, 1.0, spread=0.3, scene_label="s", rayset_label="p"))
    b = pd.Series(_timed("pretess", 16, 1.2, spread=0.3, scene_label="s", rayset_label="p"))
    assert tables.speed_verdict(a, b)[0] == tables.NO_DIFFERENCE


def test_readme_sentences_never_claim_from_rays_that_hit_nothing():
    rows = [_timed("direct", 4, 1.0, n_common_hits=0), _timed("pretess", 4, 1.5,
                                                                 n_common_hits=0)]
    for r in rows:
        r.update(rayset="shadow", cpu="c", cores=2, host="h", git_sha="x", date="d", suite="s",
                 memory_bytes=1, micro_triangles=1, build_s=0.1, hit_agreement=1.0,
                 t_err_p99=0.0, mrays_per_s=0.01, knob="N", params="{}", scene_params="",
                 rayset_params="", reference="r")
    text = tables.readme(_frame(rows))
    assert "faster" not in text.replace("is faster when", "")
    assert "no speed claim in 1" in text
    assert "no swept N" not in text


def test_ray_generator_calls_the_rayset_contract():
    from dispbench.datasets.raysets import RaySet
    from dispbench.harness.references import call_generator

    seen = {}

    def shadow(scene, points, normals, count=1, seed=0):
        seen.update(scene=scene, p=points, nrm=normals, count=count, seed=seed)
        return Rays.make(points, normals)

    rs = RaySet(shadow, "test", needs_hits=True)
    p, nrm = np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1))
    rays = call_generator(rs, "S", {"count": 5, "seed": 3, "primary": {"width": 2}}, p, nrm)
    assert len(rays) == 2 and seen["scene"] == "S" and seen["count"] == 5 and seen["seed"] == 3
    assert seen["p"] is p and seen["nrm"] is nrm
    with pytest.raises(ValueError, match="bogus"):
        call_generator(rs, "S", {"bogus": 1}, p, nrm)
    with pytest.raises(ValueError, match="needs primary hit points"):
        call_generator(rs, "S", {})


def test_direct_pretess_agreement_from_raw_files(tmp_path):
    import json

    (tmp_path / "raw").mkdir()
    ref = tmp_path / "ref.npz"
    np.savez(ref, directions=np.tile([0.0, 0.0, 1.0], (3, 1)))
    nrm = _normals([0, 0, 1], [0, 0, 1], [0, 0, 0])
    meta = np.asarray(json.dumps({"reference_path": str(ref), "scene_size": 2.0}))
    np.savez(tmp_path / "raw" / "ka.npz", t=np.array([1.0, 2.0, INF]),
             prim=np.array([0, 1, -1]), normal=nrm, meta=meta)
    np.savez(tmp_path / "raw" / "kb.npz", t=np.array([1.0, 2.2, INF]),
             prim=np.array([0, 1, -1]), normal=nrm, meta=meta)
    rows = [{"method": m, "run_key": k, "knob_value": "16", "status": "ok", "threads": 1,
             "scene": "s", "rayset": "primary", "trace_s_median": 1.0}
            for m, k in (("direct", "ka"), ("pretess", "kb"))]
    (row,) = tables.agreement_rows(_frame(rows), tmp_path)
    assert row[:5] == ["s", "primary", "16", "100", "100"]
    assert float(row[6]) == pytest.approx(0.1)  # t differs by 0.2 on a scene of size 2


def test_agreement_counts_unreadable_raw_files(tmp_path):
    """A truncated raw file is counted as not compared, with a warning, never dropped."""
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "ka.npz").write_bytes(b"PK\x03\x04 truncated")
    np.savez(tmp_path / "raw" / "kb.npz", t=np.array([1.0]))
    rows = [{"method": m, "run_key": k, "knob_value": "16", "status": "ok", "threads": 1,
             "scene": "s", "rayset": "primary", "trace_s_median": 1.0}
            for m, k in (("direct", "ka"), ("pretess", "kb"))]
    skipped: dict[str, int] = {}
    with pytest.warns(RuntimeWarning, match="agreement: skipped ka.npz"):
        assert tables.agreement_rows(_frame(rows), tmp_path, skipped=skipped) == []
    assert skipped == {"unreadable raw or reference file": 1}
    with pytest.warns(RuntimeWarning):
        text = tables.agreement_table(_frame(rows), tmp_path)
    assert "Not compared: 1 (scene, ray set, N) pair(s), unreadable raw or reference" in text


def test_crossover_table_sets_each_method_against_pretess():
    rows = []
    for n, td, th, tp in [(16, 1.0, 0.5, 2.0), (64, 1.0, 0.5, 4.0)]:
        rows += [_timed("direct", n, td), _timed("hier", n, th), _timed("pretess", n, tp)]
    text = tables.crossover_table(_frame(rows))
    lines = [ln for ln in text.splitlines() if ln.startswith("| direct") or
             ln.startswith("| hier") or ln.startswith("| march")]
    assert [ln.split(" | ")[0] for ln in lines] == ["| direct", "| hier"]  # no march rows
    assert all("N >= 16" in ln for ln in lines)
    assert "N=64: 8" in lines[1]  # pretess 4.0 s / hier 0.5 s
    # Rows with too few rays: the table says "no claim", not "at no swept N".
    few = [{**r, "n_rays": 576} for r in rows]
    assert "at no swept N" not in tables.crossover_table(_frame(few))
    assert "| no claim |" in tables.crossover_table(_frame(few))


def test_one_byte_convention_everywhere():
    """Tables, figures and captions all print bytes in IEC units from harness/units.py."""
    from dispbench.harness import tables
    from dispbench.harness.figures import common
    from dispbench.harness.units import human_bytes

    assert tables.human_bytes is human_bytes and common.human_bytes is human_bytes
    assert human_bytes(1536) == "1.5 KiB"
    assert human_bytes(912 * 1024) == "912 KiB"
    assert human_bytes(3 * 2**30) == "3 GiB"
    assert human_bytes(17) == "17 B"
    assert human_bytes(float("nan")) == ""


def test_bytes_per_micro_triangle_measured_or_modelled():
    import pandas as pd

    from dispbench.harness.units import bytes_per_micro_triangle, model_bytes_per_micro_triangle

    bpt, src = bytes_per_micro_triangle(None)
    assert bpt == model_bytes_per_micro_triangle() and "memory model" in src
    df = pd.DataFrame({"method": ["pretess", "pretess", "pretess", "direct"],
                       "status": ["ok", "ok", "out of memory", "ok"],
                       "memory_bytes": ["9000000", "4000", "", "1"],
                       "micro_triangles": ["100000", "40", "", "1e9"]})
    bpt, src = bytes_per_micro_triangle(df)  # the small run and the failure do not count
    assert bpt == 90.0 and "median of 1 pretess run" in src


def test_atomic_writer_leaves_no_temporary_and_keeps_the_old_file(tmp_path):
    import pytest

    from dispbench.datasets.atomic import write_atomic, write_text_atomic

    p = tmp_path / "a" / "x.txt"
    write_text_atomic(p, "one")

    def boom(f):
        f.write(b"half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        write_atomic(p, boom)
    assert p.read_text() == "one"
    assert [q.name for q in p.parent.iterdir()] == ["x.txt"]


def test_plugins_are_imported_once_per_process(tmp_path):
    from dispbench.methods import registry

    p = tmp_path / "count_plugin.py"
    p.write_text("import builtins\nbuiltins._dispbench_count = "
                 "getattr(builtins, '_dispbench_count', 0) + 1\n")
    import builtins

    for _ in range(3):
        registry.load_plugins([str(p)])
    assert builtins._dispbench_count == 1
    del builtins._dispbench_count


def test_agreement_pairs_that_cannot_be_compared_are_counted(tmp_path):
    rows = [{"method": m, "run_key": k, "knob_value": "16", "status": "ok", "threads": 1,
             "scene": "s", "rayset": "primary", "trace_s_median": 1.0}
            for m, k in (("direct", "ka"), ("pretess", "kb"))]
    text = tables.agreement_table(_frame(rows), tmp_path, tmp_path / "cache")
    assert "Not compared: 1 (scene, ray set, N) pair(s), raw output missing" in text


def test_raw_reference_paths_resolve_against_the_cache(tmp_path):
    from dispbench.harness.results import reference_of_raw

    assert reference_of_raw({"reference_path": "references/k/a.npz"}, tmp_path) == (
        tmp_path / "references" / "k" / "a.npz")
    assert reference_of_raw({"reference_path": "/abs/a.npz"}, tmp_path) == Path("/abs/a.npz")
