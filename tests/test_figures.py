"""The renderer and the figures: every figure function writes a non-blank image from a tiny
fixture; the renderer is deterministic by seed; missing inputs give errors naming what to run."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

import dispbench as db
from dispbench.harness.cli import main
from dispbench.harness.figures import (
    FIGURES,
    FigureContext,
    FigureUnavailable,
    ResultsMissing,
    make_figure,
    run_figures,
)
from dispbench.harness.figures.common import (
    level_column,
    render_with_caption,
    require_scene,
)
from dispbench.harness.figures.fig06_cell_indexing import cell_corners
from dispbench.harness.figures.fig07_exit_test import exit_edge
from dispbench.harness.figures.plots import PLOTS, machine_ram_bytes, pareto_front
from dispbench.harness.figures.style import plt
from dispbench.harness.render import render, render_with_info
from dispbench.harness.units import human_bytes, model_bytes_per_micro_triangle

DIAGRAMS = ["fig02_cells2d", "fig03_displacement1d", "fig05_shell3d", "fig06_cell_indexing",
            "fig07_exit_test"]
TINY = {"width": 20, "height": 16, "spp": 1}


def _assert_nonblank(png: Path) -> None:
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 10 and img.shape[1] > 10
    flat = img[..., :3].reshape(-1, 3)
    assert len(np.unique(flat, axis=0)) > 1, f"{png} is a single colour"
    assert flat.std() > 0.02, f"{png} is nearly uniform"


def _ctx(tmp_path: Path, **kw: object) -> FigureContext:
    # PNG only at a low resolution keeps the many plot tests fast; the diagram test asks
    # for the PDF too.
    base = {**TINY, "formats": ("png",), "dpi": 50}
    return FigureContext(results_dir=tmp_path / "results", out_dir=tmp_path / "figures",
                         cache_dir=tmp_path / "renders", progress=False, threads=1,
                         **{**base, **kw})


def _write_runs(tmp_path: Path, minimal: bool = False) -> Path:
    """A small runs.csv in the results schema: three methods, two scenes, two ray sets.

    The numbers are synthetic (shapes like the real ones), only for exercising the plots.
    ``minimal`` leaves out every optional column.
    """
    rows = []
    for scene in ("icosphere-s0-r1", "pottery"):
        for rayset in ("primary", "random"):
            for N in (1, 4, 16, 64):
                for method, knob, kv, mem, speed in (
                    ("direct", "N", N, 2628, 5.0 / (1 + 0.05 * N)),
                    ("pretess", "N", N, 75 * 20 * N * N, 40.0 / (1 + 0.001 * N)),
                    ("march", "step", 0.5 / N, 3000, 2.0 / (1 + 0.1 * N)),
                ):
                    for threads in (1, 2):
                        rows.append({
                            "run_key": f"{method}-{scene}-{rayset}-{N}-{threads}",
                            "method": method, "knob": knob, "knob_value": kv,
                            "params": json.dumps({knob: kv, "N": N} if knob != "N" else {"N": N}),
                            "scene": scene, "scene_params": "{}", "scene_key": "0123abcd",
                            "rayset": rayset, "rayset_params": "{}",
                            "date": "2026-01-01T00:00:00",
                            "n_rays": 4096, "threads": threads, "build_s": 1e-4 * N * N,
                            "trace_s_median": 0.01, "mrays_per_s": speed * threads,
                            "memory_bytes": mem, "peak_rss_bytes": mem + 5e7,
                            "micro_triangles": 20 * N * N, "t_err_p50": 0.02 / N ** 2,
                            "t_err_p99": 0.1 / N ** 2, "t_err_max": 0.2 / N ** 2,
                            "mean_cells": 3.0 * N if method == "direct" else "",
                            "mean_steps": 5.0 * N if method == "march" else "",
                            "status": "ok", "reason": "",
                        })
    rows.append({**rows[-1], "run_key": "pretess-oom", "method": "pretess", "knob_value": 4096,
                 "status": "oom", "reason": "out of memory", "mrays_per_s": ""})
    df = pd.DataFrame(rows)
    if minimal:
        df = df.drop(columns=["peak_rss_bytes", "micro_triangles", "t_err_max",
                              "mean_steps", "t_err_p50", "trace_s_median", "reason"])
    out = tmp_path / "results" / "runs.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(out, index=False)
    return out


# -- figures ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", DIAGRAMS)
def test_diagram_writes_nonblank_png_and_pdf(tmp_path: Path, name: str) -> None:
    paths = make_figure(name, _ctx(tmp_path, formats=("png", "pdf")))
    assert [p.name for p in paths] == [f"{name}.png", f"{name}.pdf"]
    assert paths[1].stat().st_size > 1000
    _assert_nonblank(paths[0])


def test_sphere_levels_figure_renders(tmp_path: Path) -> None:
    paths = make_figure("fig04_sphere_levels", _ctx(tmp_path))
    _assert_nonblank(paths[0])


@pytest.mark.parametrize("minimal", [False, True], ids=["all-columns", "optional-missing"])
@pytest.mark.parametrize("name", sorted(PLOTS))
def test_plot_writes_nonblank_image(tmp_path: Path, name: str, minimal: bool) -> None:
    _write_runs(tmp_path, minimal)
    ctx = _ctx(tmp_path)
    if minimal and name == "plot_cells_vs_n":
        # mean_cells stays (only mean_steps is dropped): the plot must still draw.
        assert "mean_cells" in pd.read_csv(ctx.runs_csv).columns
    paths = make_figure(name, ctx)
    _assert_nonblank(paths[0])


@pytest.mark.parametrize("name", sorted(PLOTS))
def test_missing_results_names_the_suite(tmp_path: Path, name: str) -> None:
    with pytest.raises(ResultsMissing, match=r"runs\.csv not found.*make bench.*--suite"):
        make_figure(name, _ctx(tmp_path))


def test_missing_rows_names_the_suite(tmp_path: Path) -> None:
    path = _write_runs(tmp_path)
    df = pd.read_csv(path)
    df.assign(status="timeout").to_csv(path, index=False)
    with pytest.raises(ResultsMissing, match="no ok rows.*make bench"):
        make_figure("plot_speed_vs_n", _ctx(tmp_path))
    df[df["scene"] != "icosphere-s0-r1"].to_csv(path, index=False)
    with pytest.raises(ResultsMissing, match="sphere scene.*make bench"):
        make_figure("plot_error_vs_n", _ctx(tmp_path))


def test_run_figures_records_missing_and_upserts_timings(tmp_path: Path) -> None:
    ctx = _ctx(tmp_path)
    res = run_figures(ctx, ["fig03_displacement1d", "plot_memory_vs_n"])
    assert [r.status for r in res] == ["ok", "missing"]
    assert "make bench" in res[1].message
    run_figures(ctx, ["fig06_cell_indexing"])
    with (ctx.out_dir / "timings.csv").open() as f:
        rows = {r["figure"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"fig03_displacement1d", "plot_memory_vs_n", "fig06_cell_indexing"}
    assert float(rows["fig06_cell_indexing"]["seconds"]) > 0


def test_missing_scene_is_named(tmp_path: Path) -> None:
    with pytest.raises(FigureUnavailable, match="'no-such-scene'.*not registered"):
        require_scene("figX", "no-such-scene")


def test_every_registered_figure_is_named_after_its_output() -> None:
    paper = [n for n in FIGURES if n.startswith("fig")]
    assert paper == [f"fig{i:02d}_{s}" for i, s in enumerate(
        ["bumpy", "cells2d", "displacement1d", "sphere_levels", "shell3d", "cell_indexing",
         "exit_test", "smooth_levels", "pottery", "terrain"], start=1)]
    assert set(PLOTS) <= set(FIGURES)


def test_caption_gives_micro_triangles_and_both_memories(tmp_path: Path) -> None:
    ctx = _ctx(tmp_path)
    sc = db.scene("icosphere")
    paths = render_with_caption(ctx, "caption_test", sc, 8, "t", 20, 16, 1)
    _assert_nonblank(paths[0])
    note = ctx.notes[-1]
    micro = 20 * 8 * 8
    assert f"{micro:,} micro-triangles" in note
    m = db.method("direct", N=8, threads=1)
    m.prepare(sc)
    assert f"direct used {human_bytes(m.memory_bytes())};" in note
    # No pretess rows in the (absent) results: pretess's own memory model per micro-triangle.
    bpt = model_bytes_per_micro_triangle()
    assert f"storing them would need {human_bytes(micro * bpt)} (~{bpt:.0f} B/tri" in note


# -- geometry helpers behind the diagrams ---------------------------------------------------
@pytest.mark.parametrize("N", [1, 2, 3, 7])
def test_cell_corners_follow_the_convention(N: int) -> None:
    cells = cell_corners(N)
    assert len(cells) == N * N
    assert sum(k == "lower" for k, _, _ in cells) == N * (N + 1) // 2
    for kind, ijk, corners in cells:
        assert sum(ijk) == (N - 1 if kind == "lower" else N - 2)
        assert all(sum(c) == N and min(c) >= 0 for c in corners)
        centroid = np.mean(corners, axis=0) / N          # barycentrics of the cell centre
        assert tuple(np.minimum(np.floor(centroid * N), N - 1).astype(int)) == ijk


def test_exit_edge_matches_the_crossed_edge_for_parallel_normals() -> None:
    # With all normals along z the test is planar: the exit edge is the one the projected
    # ray really crosses after entering across a-b.
    import dispbench.harness.figures.fig07_exit_test as f7

    rng = np.random.default_rng(3)
    saved = (f7.N_A, f7.N_B, f7.N_C)
    f7.N_A = f7.N_B = f7.N_C = np.array([0.0, 0.0, 1.0])
    try:
        a, b = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
        checked = 0
        for _ in range(200):
            c = np.array([rng.uniform(-0.5, 1.5), rng.uniform(0.3, 1.5), 0.0])
            x0 = rng.uniform(0.05, 0.95)
            o = np.array([x0, -1.0, rng.uniform(-1, 1)])
            d = np.array([rng.uniform(-1, 1), 1.0, rng.uniform(-1, 1)])
            d[:2] *= 1.0 / d[1]
            entry = o + (0 - o[1]) * d   # the point on line y = 0
            if not 0 < entry[0] < 1:
                continue
            edge = exit_edge(a, b, c, o, d)
            p, q = (b, c) if edge == "b-c" else (a, c)
            # The projected ray meets segment p-q after its entry (t = 1 on y = 0).
            t, s = np.linalg.solve(np.array([d[:2], p[:2] - q[:2]]).T, p[:2] - o[:2])
            assert 0 <= s <= 1 and t > 1.0
            checked += 1
        assert checked > 50
    finally:
        f7.N_A, f7.N_B, f7.N_C = saved


def test_pareto_front() -> None:
    mem = np.array([10.0, 20.0, 30.0, 15.0, 40.0])
    speed = np.array([1.0, 5.0, 4.0, 0.5, 9.0])
    assert pareto_front(mem, speed).tolist() == [0, 1, 4]


def test_level_column_uses_params_when_the_knob_is_not_n(tmp_path: Path) -> None:
    df = pd.read_csv(_write_runs(tmp_path))
    N = level_column(df)
    march = df["method"] == "march"
    assert (N[march] == pd.Series([json.loads(p)["N"] for p in df.loc[march, "params"]],
                                  index=df.index[march])).all()


def test_machine_ram_reads_memtotal(tmp_path: Path) -> None:
    p = tmp_path / "meminfo"
    p.write_text("MemTotal:       16384 kB\nMemFree: 1 kB\n")
    assert machine_ram_bytes(p) == 16384 * 1024
    assert machine_ram_bytes(tmp_path / "absent") is None


# -- renderer ----------------------------------------------------------------------------------
def _tiny_render(tmp_path: Path, seed: int, mode: str = "ao", cache: bool = False):
    return render_with_info("icosphere", "direct", 4, 24, 20, 2, seed, mode, threads=1,
                            cache=cache, cache_dir=tmp_path / "renders", progress=False)


def test_render_is_deterministic_by_seed(tmp_path: Path) -> None:
    a, _ = _tiny_render(tmp_path, 0)
    b, _ = _tiny_render(tmp_path, 0)
    c, _ = _tiny_render(tmp_path, 1)
    assert a.shape == (20, 24, 3) and a.dtype == np.float64
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 0.0 <= a.min() and a.max() <= 1.0


def test_render_cache_returns_the_same_image(tmp_path: Path) -> None:
    a, info_a = _tiny_render(tmp_path, 5, cache=True)
    b, info_b = _tiny_render(tmp_path, 5, cache=True)
    assert not info_a.cached and info_b.cached
    assert info_a.key == info_b.key and np.array_equal(a, b)
    assert info_b.memory_bytes == info_a.memory_bytes > 0
    assert info_b.micro_triangles == 20 * 16
    _, info_c = _tiny_render(tmp_path, 6, cache=True)
    assert info_c.key != info_a.key


def test_render_shading_is_lit_towards_the_light(tmp_path: Path) -> None:
    # The icosphere's light is up-right of the camera: the lit half of the sphere must be
    # brighter than the far half; misses are the flat background.
    img = render("icosphere", "direct", 16, 40, 40, 1, 0, "shade", threads=1, cache=False,
                 progress=False)
    lum = img.mean(axis=2)
    assert lum[12:20, 22:30].mean() > lum[24:32, 10:18].mean()
    assert np.allclose(img[0, 0], img[0, -1])


def test_render_normals_mode_and_bad_input(tmp_path: Path) -> None:
    img = render("icosphere", "direct", 2, 16, 16, 1, 0, "normals", cache=False,
                 progress=False)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 2
    with pytest.raises(ValueError, match="mode"):
        render("icosphere", "direct", 2, 16, 16, 1, 0, "pathtrace", cache=False)
    with pytest.raises(ValueError, match="spp"):
        render("icosphere", "direct", 2, 16, 16, 0, 0, cache=False)
    with pytest.raises(ValueError, match="unknown method"):
        render("icosphere", "nope", 2, 16, 16, 1, 0, cache=False)
    with pytest.raises(ValueError, match="N_per_face"):
        render("icosphere", "direct", "adaptive", 16, 16, 1, 0, cache=False)


# -- command line ------------------------------------------------------------------------------
def test_render_cli_writes_png(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "img.png"
    rc = main(["render", "--scene", "icosphere", "--method", "direct", "--N", "4", "--out",
               str(out), "--size", "24x20", "--spp", "1", "--seed", "0",
               "--threads", "1"])
    assert rc == 0
    _assert_nonblank(out)
    assert json.loads(capsys.readouterr().out)["micro_triangles"] == 320
    assert (tmp_path / "cache" / "renders").is_dir()


def test_figures_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figs"
    rc = main(["figures", "--only", "fig06_cell_indexing", "--results", str(tmp_path),
               "--out", str(out), "--quiet"])
    assert rc == 0 and (out / "fig06_cell_indexing.png").exists()
    before = sorted(out.iterdir())
    rc = main(["figures", "--only", "plot_build_vs_n", "--results", str(tmp_path),
               "--out", str(out), "--quiet"])
    # Without runs.csv a plot fails before anything is written (issue 20, item 9).
    assert rc == 2 and sorted(out.iterdir()) == before
    assert "make bench" in capsys.readouterr().err
    assert main(["figures", "--only", "nope", "--out", str(out)]) == 2


def _two_balls(blocker: bool) -> db.Scene:
    """A flat-faced ball under a point light, with (or without) a second ball between them."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    v = np.asarray(m.vertices)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    f = np.asarray(m.faces)
    verts, faces, normals = [v], [f], [v]
    if blocker:
        verts.append(0.6 * v + [0.0, 0.0, 2.5])
        faces.append(f + len(v))
        normals.append(v)
    meta = {"camera": {"eye": [0.0, -7.0, 0.6], "target": [0.0, 0.0, 0.6], "fov_deg": 40.0},
            "light": [0.0, 0.0, 9.0]}
    return db.Scene(np.concatenate(verts), np.concatenate(faces), np.concatenate(normals),
                    displacement={"type": "constant", "value": 0.0}, name="two-balls",
                    meta=meta)


def test_shadow_rays_go_through_the_method(tmp_path: Path) -> None:
    # The upper ball shadows the top of the lower one: with it, pixels of the lower ball get
    # darker (never brighter), by the diffuse term; without it they are lit.
    opts = {"threads": 1, "cache": False, "progress": False}
    alone = render(_two_balls(False), "direct", 2, 48, 48, 1, 0, "shade", **opts)
    shaded = render(_two_balls(True), "direct", 2, 48, 48, 1, 0, "shade", **opts)
    background = np.all(np.isclose(alone, alone[0, 0]), axis=2)
    lower = ~background
    lower[:14] = False   # the rows where the upper ball is drawn
    diff = shaded.mean(axis=2)[lower] - alone.mean(axis=2)[lower]
    assert (diff < -0.05).sum() > 20
    assert diff.max() < 1e-9


def test_a_broken_figure_does_not_stop_the_others(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(ctx: FigureContext) -> list[Path]:
        raise ValueError("render: scene 'x' has no meta['light'] (a point light)")

    monkeypatch.setitem(FIGURES, "broken", broken)
    res = run_figures(_ctx(tmp_path), ["broken", "fig03_displacement1d"])
    assert [r.status for r in res] == ["error", "ok"]
    assert "meta['light']" in res[0].message


@pytest.mark.parametrize("name, scene_name", [
    ("fig01_bumpy", "bumpy"), ("fig08_smooth_levels", "icosphere-smooth"),
    ("fig09_pottery", "pottery"), ("fig10_terrain", "terrain")])
def test_scene_figures_run_on_a_stand_in_scene(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               name: str, scene_name: str) -> None:
    # The real scenes are large; a small icosphere stands in for each so the
    # figure code runs here too (levels kept small: meta N, per-face N).
    from dispbench.datasets.scenes import SCENES

    def stand_in(**_: object) -> db.Scene:
        sc = db.scene("icosphere")
        sc.meta.update({"N": 3, "N_per_face": np.arange(1, sc.num_faces + 1) % 4 + 1})
        return sc

    monkeypatch.setitem(SCENES, scene_name, stand_in)
    ctx = _ctx(tmp_path)
    paths = make_figure(name, ctx)
    _assert_nonblank(paths[0])
    if name in ("fig09_pottery", "fig10_terrain"):
        levels = 3 ** 2 * 20 if name == "fig09_pottery" else int(
            ((np.arange(1, 21) % 4 + 1) ** 2).sum())
        assert f"{levels:,} micro-triangles represented" in ctx.notes[-1]


# -- plots never leave rows out silently ----------------------------------------------------
def test_plots_say_how_many_rows_they_draw(tmp_path: Path) -> None:
    _write_runs(tmp_path)
    ctx = _ctx(tmp_path, kept_figures=[])
    make_figure("plot_speed_vs_n", ctx)
    n = len(pd.read_csv(ctx.runs_csv))
    note = next(x for x in ctx.notes if x.startswith("plot_speed_vs_n"))
    assert f"Drawn: {n - 1} of {n} rows of runs.csv; not drawn: 1 oom." in note
    legend = ctx.kept_figures[0].legends[0]
    labels = {t.get_text() for t in legend.get_texts()}
    # One entry per method and one per thread count (line style), both counts drawn.
    assert {"direct", "pretess", "march", "1 thread", "2 threads"} <= labels
    lines = {ln.get_linestyle() for ax in ctx.kept_figures[0].axes for ln in ax.get_lines()
             if ln.get_label().startswith("direct")}
    assert lines == {"-", "--"}
    assert legend.get_title().get_text().startswith("Drawn:")  # on the figure, not a log


def test_cells_nodes_plot_counts_what_it_leaves_out(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """pretess (no work counters), a per-face row and a hier row missing its node counter are
    each counted under the figure; every other row is drawn, at both thread counts."""
    import json

    from dispbench.harness.figures import plot_cells_nodes

    rows = []
    for N in (16, 64, 256):
        for th in (1, 2):
            common = {"knob": "N", "knob_value": N, "params": json.dumps({"N": N}),
                      "scene": "icosphere", "scene_params": "{}", "rayset": "primary",
                      "rayset_params": "{}", "date": "2026-01-01", "status": "ok",
                      "threads": th}
            rows += [{**common, "method": "direct", "mean_cells": 0.3 * N},
                     {**common, "method": "hier", "mean_cells": 6.0, "mean_nodes": 20.0,
                      "mean_subs": 40.0},
                     {**common, "method": "march", "mean_steps": 0.2 * N},
                     {**common, "method": "pretess"}]
    rows.append({**rows[1], "mean_nodes": None})
    rows.append({**rows[0], "knob": "N", "knob_value": "per-face", "params": "{}"})
    ctx = _ctx(tmp_path)
    ctx.runs_csv.parent.mkdir(parents=True)
    pd.DataFrame(rows).to_csv(ctx.runs_csv, index=False)
    make_figure(plot_cells_nodes.NAME, ctx)
    note = next(x for x in ctx.notes if x.startswith(plot_cells_nodes.NAME))
    n = len(rows)
    assert f"Drawn: {n - 8} of {n} rows" in note, note
    assert "6 of methods with no work counters here (e.g. pretess)" in note
    assert "1 with no single level N (per-face)" in note
    assert "1 with a non-positive or missing work (log axis)" in note


def test_log_ticks_read_as_plain_numbers() -> None:
    from dispbench.harness.figures.plots import finish_axes
    from dispbench.harness.figures.style import plt

    fig, ax = plt.subplots()
    ax.plot([20, 40, 80, 160, 320, 640], [10.2, 10.3, 10.35, 10.4, 10.45, 10.5])
    finish_axes(ax, "t", "N", "Mrays/s", x_values=np.array([20, 40, 80, 160, 320, 640]))
    fig.canvas.draw()
    xs = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    ys = [t.get_text() for t in ax.get_yticklabels() + ax.get_yminorticklabels()
          if t.get_text()]
    assert xs == ["20", "40", "80", "160", "320", "640"]
    assert ys and all("times" not in y and "^" not in y for y in ys), ys
    assert not [t for t in ax.get_xminorticklabels() if t.get_text()]
    plt.close(fig)


def test_swept_level_ticks_are_thinned_so_labels_never_touch() -> None:
    from dispbench.harness.figures.plots import finish_axes
    from dispbench.harness.figures.style import plt

    fig, ax = plt.subplots()
    levels = np.array([1, 4, 16, 64, 100, 256])
    ax.plot(levels, levels)
    finish_axes(ax, "t", "N", "y", x_values=levels)
    assert list(ax.get_xticks()) == [1, 4, 16, 64, 256]  # 100 sits too close to 64
    plt.close(fig)


# -- readable at 100 %: every plot, from a suite of four experiments ---------------------------
# Two own meshes (their scene parameters are long JSON) and two icosphere subdivisions: four
# scenes that share a registry name in pairs and must never share a panel.
MESH_A = {"displacement": {"amplitude": 0.02, "type": "noise"},
          "path": "/home/someone/projects/displaced-meshes/models/torus_highres.obj"}
MESH_B = {**MESH_A, "path": "/home/someone/projects/displaced-meshes/models/noisy_ball.obj"}
FOUR_SCENES = [("icosphere", "{}"), ("icosphere", '{"subdivisions":2}'),
               ("mesh", json.dumps(MESH_A, sort_keys=True, separators=(",", ":"))),
               ("mesh", json.dumps(MESH_B, sort_keys=True, separators=(",", ":")))]
RAYSETS = [("primary", '{"height":96,"width":96}'), ("random", '{"count":4096,"seed":1}')]
# The panels drawn: every scene with primary rays, the first also with random rays (five
# panels, one page: a second page is tested on its own, so the fixture stays fast).
EXPERIMENTS = [(sc, RAYSETS[0]) for sc in FOUR_SCENES] + [(FOUR_SCENES[0], RAYSETS[1])]
LEVELS = (1, 4, 16, 64, 100, 256, 1024, 4096)
ALL_PLOTS = sorted(PLOTS) + ["plot_cache", "plot_cells_nodes_vs_n"]


def _write_experiments(tmp_path: Path, experiments: list | None = None) -> Path:
    """A synthetic runs.csv (written by the harness's own writer, so with every contract
    column) of ``experiments`` (scene, ray set) pairs: the built-in methods, a plug-in with
    a long name, cache budgets, two thread counts and N up to 4096 (whose default tick
    labels were '1.02e+03 4.1e+03'). Numbers are shapes, not measurements."""
    from dispbench.harness.results import write_rows

    rows = []
    n_rays = 9216

    def add(method: str, scene: tuple[str, str], rays: tuple[str, str], N: int, th: int,
            mem: float, speed: float, **extra: object) -> None:
        t_med = n_rays / (speed * th * 1e6)
        params = extra.pop("params", {"N": N})
        knob = extra.pop("knob", "N")
        rows.append({
            "run_key": f"k{len(rows)}", "method": method, "knob": knob,
            "knob_value": params.get(knob, N), "params": params, "scene": scene[0],
            "scene_params": scene[1], "scene_key": f"s{FOUR_SCENES.index(scene)}",
            "rayset": rays[0], "rayset_params": rays[1], "n_rays": n_rays, "threads": th,
            "git_sha": "abc123", "git_dirty": "false", "cpu": "test cpu", "host": "test",
            "date": "2026-01-01T00:00:00", "build_s": 1e-5 * N * N + 1e-3,
            "trace_s_median": t_med, "trace_s_min": 0.9 * t_med, "trace_s_max": 1.25 * t_med,
            "repeats": 3, "mrays_per_s": n_rays / t_med / 1e6, "memory_bytes": mem,
            "peak_rss_bytes": mem + 6e7, "rss_before_prepare_bytes": 6e7,
            "micro_triangles": 80 * N * N, "reference": "analytic sphere r=1"
            if scene[0] == "icosphere" else "direct N=1024",
            "t_err_p50": 0.01 / N ** 2, "t_err_p99": 0.1 / N ** 2, "t_err_max": 0.3 / N ** 2,
            "status": "ok", **extra})

    for scene, rays in experiments or EXPERIMENTS:
        for th in (1, 2):
            for N in LEVELS:
                add("direct", scene, rays, N, th, 6700, 5.0 / (1 + 0.02 * N),
                    mean_cells=2.0 + 0.3 * N)
                add("hier", scene, rays, N, th, 5000 + 40 * N * N, 3.0 / (1 + 0.001 * N),
                    mean_cells=6.0, mean_nodes=20.0 + N ** 0.5, mean_subs=40.0)
                add("march", scene, rays, N, th, 6800, 1.0 / (1 + 0.05 * N),
                    knob="step", params={"step": 0.5 / N, "N": N}, mean_steps=2.0 + 0.2 * N)
                add("fancy_plugin_method_with_a_long_name", scene, rays, N, th,
                    9000 + 10 * N * N, 2.0 / (1 + 0.01 * N))
                if N <= 256:
                    add("pretess", scene, rays, N, th, 93.0 * 80 * N * N,
                        40.0 / (1 + 0.002 * N))
        # The cache on the same rays (their order unset: "given"), direct and pretess at
        # N = 16 and one thread its references.
        for frac in (0.05, 0.25, 1.0):
            for keep in (False, True):
                add("cache", scene, rays, 16, 1, frac * 93.0 * 80 * 256,
                    1.5 * frac ** 0.3 * (1.3 if keep else 1.0),
                    params={"N": 16, "budget_fraction": frac, "keep": keep})
    out = tmp_path / "results" / "runs.csv"
    write_rows(out, rows)
    return out


def _texts(fig) -> list:
    """Every visible, non-empty text of a figure that a reader sees: the figure's title and
    notes, legend entries and titles, and per panel its title, axis labels, tick labels (the
    ones in view) and point labels."""
    out = list(fig.texts)   # the figure's title (suptitle) is among them
    for leg in fig.legends:
        out += [leg.get_title(), *leg.get_texts()]
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        out += [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
        for axis in (ax.xaxis, ax.yaxis):
            out += _drawn_tick_labels(axis)
    return [t for t in out if t.get_visible() and t.get_text().strip()]


def _drawn_tick_labels(axis) -> list:
    # Exactly the ticks matplotlib draws (major and minor, inside the view): its own
    # selection, not the code under test's.
    return [lab for tick in axis._update_ticks() for lab in (tick.label1, tick.label2)
            if lab.get_visible() and lab.get_text().strip()]


def _overlaps(fig) -> list[tuple[str, str]]:
    fig.draw_without_rendering()
    r = fig.canvas.get_renderer()
    texts = _texts(fig)
    boxes = np.array([t.get_window_extent(r).extents for t in texts])   # x0 y0 x1 y1
    x0, y0, x1, y1 = (boxes[:, i][:, None] for i in range(4))
    # Touching edges are allowed (half a pixel): only boxes that share area overlap.
    hit = ((x0 < x1.T - 0.5) & (x0.T < x1 - 0.5) & (y0 < y1.T - 0.5) & (y0.T < y1 - 0.5))
    i, j = np.nonzero(np.triu(hit, 1))
    return [(texts[a].get_text(), texts[b].get_text()) for a, b in zip(i, j, strict=True)]


@pytest.fixture(scope="module")
def four_scene_figures(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every comparison plot drawn once from the four-experiment runs.csv, figures kept."""
    from dispbench.harness.tables import load_frame

    tmp = tmp_path_factory.mktemp("four")
    _write_experiments(tmp)
    out = {}
    for name in ALL_PLOTS:
        ctx = _ctx(tmp, kept_figures=[], dpi=30)
        paths = make_figure(name, ctx)
        out[name] = (ctx, paths)
    labels = sorted(set(load_frame(tmp / "results")["scene_label"]))
    yield {"figs": out, "scene_labels": labels}
    for ctx, _ in out.values():
        for f in ctx.kept_figures:
            plt.close(f)


@pytest.mark.parametrize("name", ALL_PLOTS)
def test_plot_is_readable_at_100_percent(four_scene_figures: dict, name: str) -> None:
    """No two texts of a figure overlap, the figure (legend and notes included) stays under
    the width bound, no page holds more than MAX_PANELS panels, and titles are short."""
    from dispbench.harness.figures.layout import MAX_PANELS, MAX_WIDTH_IN, TITLE_CHARS

    ctx, paths = four_scene_figures["figs"][name]
    assert len(ctx.kept_figures) == len(paths) >= 1
    for fig, png in zip(ctx.kept_figures, paths, strict=True):
        assert _overlaps(fig) == [], f"{png.name}: overlapping texts"
        r = fig.canvas.get_renderer()
        width_in = fig.get_tightbbox(r).width
        assert width_in <= MAX_WIDTH_IN, f"{png.name} is {width_in:.1f} in wide"
        img = mpimg.imread(png)
        assert img.shape[1] <= (MAX_WIDTH_IN + 0.2) * ctx.dpi
        panels = [ax for ax in fig.axes if ax.get_visible()]
        assert 1 <= len(panels) <= MAX_PANELS
        for ax in panels:
            lines = ax.get_title().split("\n")
            assert len(lines) <= 5 and max(map(len, lines)) <= TITLE_CHARS, lines


def _tick_texts(ax, axis: str) -> list[str]:
    return [t.get_text() for t in _drawn_tick_labels(ax.xaxis if axis == "x" else ax.yaxis)]


@pytest.mark.parametrize("name", ALL_PLOTS)
def test_ticks_are_plain_numbers_and_iec_bytes(four_scene_figures: dict, name: str) -> None:
    """N ticks are integers, memory ticks plain numbers with an IEC unit, and no tick is
    written as 1e+06 or 1.02e+03."""
    ctx, _ = four_scene_figures["figs"][name]
    iec = re.compile(r"^\d+(\.\d+)? (B|KiB|MiB|GiB|TiB)$")
    for fig in ctx.kept_figures:
        for ax in (a for a in fig.axes if a.get_visible()):
            for axis, label in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
                ticks = _tick_texts(ax, axis)
                assert ticks, f"{name}: no tick labels on {label!r}"
                assert not [t for t in ticks if re.search(r"\de[+-]", t)], ticks
                if label == "N":
                    assert all(t.isdigit() for t in ticks), ticks
                    assert len(ticks) >= 2 or len(set(ax.get_lines()[0].get_xdata())) == 1
                if "memory" in label:
                    assert "IEC" in label
                    assert all(iec.match(t) for t in ticks), ticks


def test_every_plot_keeps_the_four_experiments_apart(four_scene_figures: dict) -> None:
    """Two meshes and two icosphere subdivisions: in every plot that draws a scene, each
    of the four has panels of its own, titled so that a reader tells them apart."""
    from dispbench.harness.figures.layout import short

    labels = four_scene_figures["scene_labels"]
    assert len(labels) == 4
    shorts = {lab: short(lab) for lab in labels}
    assert len(set(shorts.values())) == 4, shorts
    sphere_only = {"plot_error_vs_n"}
    for name, (ctx, _) in four_scene_figures["figs"].items():
        titles = [ax.get_title() for f in ctx.kept_figures for ax in f.axes
                  if ax.get_visible()]
        want = [lab for lab in labels if name not in sphere_only or "icosphere" in lab]
        for lab in want:
            mine = [t for t in titles if t.startswith(shorts[lab] + "\n") or t == shorts[lab]]
            assert mine, f"{name}: no panel titled {shorts[lab]!r}; titles: {titles}"
        # And no panel's title names two of them.
        for t in titles:
            assert sum(t == s or t.startswith(s + "\n") for s in shorts.values()) == 1, t


def test_speed_error_bars_span_the_repeats(four_scene_figures: dict) -> None:
    """The bar of each speed point runs from n_rays / trace_s_max to n_rays / trace_s_min
    (Mrays/s), checked on one panel against the fixture's own formula."""
    ctx, _ = four_scene_figures["figs"]["plot_speed_vs_n"]
    fig = ctx.kept_figures[0]
    ax = next(a for a in fig.axes if a.get_visible())
    from matplotlib.collections import LineCollection

    segs = [s for c in ax.collections if isinstance(c, LineCollection)
            for s in c.get_segments()]
    assert segs, "no error bars"
    n_rays = 9216
    # direct at one thread, N = 1 (the first panel's fixture numbers):
    t_med = n_rays / (5.0 / 1.02 * 1e6)
    lo, hi = n_rays / (1.25 * t_med) / 1e6, n_rays / (0.9 * t_med) / 1e6
    assert any(np.isclose(s[0][0], 1.0) and np.allclose(sorted([s[0][1], s[1][1]]), [lo, hi],
                                                        rtol=1e-3) for s in segs)
    # Every bar brackets its line's point.
    for ln in ax.get_lines():
        for x, y in zip(ln.get_xdata(), ln.get_ydata(), strict=True):
            near = [s for s in segs if np.isclose(s[0][0], x)
                    and min(s[0][1], s[1][1]) <= y * (1 + 1e-6)
                    and max(s[0][1], s[1][1]) >= y * (1 - 1e-6)]
            assert near, (ln.get_label(), x, y)


def test_speed_vs_memory_points_carry_their_n(four_scene_figures: dict) -> None:
    ctx, _ = four_scene_figures["figs"]["plot_speed_vs_memory"]
    shown = [t.get_text() for f in ctx.kept_figures for ax in f.axes for t in ax.texts
             if t.get_visible()]
    assert shown and set(shown) <= {str(n) for n in LEVELS}
    assert {"1", "4096"} <= set(shown)


def test_plot_pages_are_named_and_stale_pages_removed(tmp_path: Path) -> None:
    """Seven scenes make two pages (no figure holds more than six panels); a page an
    earlier run left beyond this run's count is deleted."""
    from dispbench.harness.results import write_rows

    rows = [{"run_key": f"k{i}-{N}", "method": "direct", "knob": "N", "knob_value": N,
             "params": {"N": N}, "scene": "icosphere", "scene_params": {"subdivisions": i},
             "rayset": "primary", "rayset_params": "{}", "threads": 1, "date": "2026-01-01",
             "build_s": 0.01 * N, "status": "ok"} for i in range(7) for N in (1, 4)]
    write_rows(tmp_path / "results" / "runs.csv", rows)
    ctx = _ctx(tmp_path, dpi=20, kept_figures=[])
    stale = ctx.out_dir / "plot_build_vs_n_p7.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    paths = make_figure("plot_build_vs_n", ctx)
    assert [p.name for p in paths] == ["plot_build_vs_n.png", "plot_build_vs_n_p2.png"]
    assert not stale.exists()
    panels = [[ax.get_title() for ax in f.axes if ax.get_visible()] for f in ctx.kept_figures]
    assert [len(p) for p in panels] == [4, 3]   # as even as can be
    assert len({t for p in panels for t in p}) == 7
    assert all("(1 of 2)" in f.texts[0].get_text() or "(2 of 2)" in f.texts[0].get_text()
               for f in ctx.kept_figures)
    for f in ctx.kept_figures:
        plt.close(f)


def test_paginate_keeps_a_scene_together() -> None:
    from dispbench.harness.figures.layout import paginate

    groups = [((s, r), None) for s, n in (("a", 2), ("b", 3), ("c", 2), ("d", 9))
              for r in range(n)]
    pages = paginate(groups, max_panels=6)
    assert [[k for k, _ in p] for p in pages][0] == [("a", 0), ("a", 1), ("b", 0), ("b", 1),
                                                     ("b", 2)]
    assert [len(p) for p in pages] == [5, 2, 5, 4]
    assert sum(len(p) for p in pages) == len(groups)


def test_short_titles_keep_head_and_tail() -> None:
    from dispbench.harness.figures.layout import short

    a = short('mesh {"displacement":{"amplitude":0.02},"path":"/a/b/c/d/e/torus_highres.obj"}')
    b = short('mesh {"displacement":{"amplitude":0.02},"path":"/a/b/c/d/e/noisy_ball.obj"}')
    assert a != b and a.startswith("mesh") and a.endswith('torus_highres.obj"}')
    assert all(len(x) <= 30 for x in a.split("\n") + b.split("\n"))
    assert short("icosphere") == "icosphere"


def test_every_method_gets_a_fixed_style() -> None:
    from dispbench.harness.figures.style import method_style
    from dispbench.methods import registry

    builtin = {str(registry.get(m).plot_style["color"]) for m in registry.BUILTIN
               if registry.get(m).plot_style}
    assert method_style("cache")["color"] == registry.get("cache").plot_style["color"]
    a, b = method_style("my_plugin"), method_style("my_plugin")
    assert a == b and a["color"] not in builtin
    styles = {(method_style(f"plugin{i}")["color"], method_style(f"plugin{i}")["marker"])
              for i in range(20)}
    assert len(styles) >= 12   # 64 colour x marker pairs: few collisions among 20 names
    # Fixed across processes: not Python's salted str hash.
    import subprocess
    import sys

    import dispbench.harness.figures.style as style_module

    # The style module alone (it imports only matplotlib), so the child starts quickly.
    code = ("import importlib.util as u; s = u.spec_from_file_location('style', "
            f"{style_module.__file__!r}); m = u.module_from_spec(s); s.loader.exec_module(m); "
            "print(m.method_style('my_plugin')['color'], m.method_style('my_plugin')['marker'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**__import__("os").environ, "PYTHONHASHSEED": "7"})
    assert out.stdout.split() == [a["color"], a["marker"]]


def test_bytes_ticks_are_iec() -> None:
    from dispbench.harness.units import bytes_tick_formatter

    f = bytes_tick_formatter()
    assert [f(v, 0) for v in (512, 1024, 32 * 1024, 2**20, 1.5 * 2**30)] == [
        "512 B", "1 KiB", "32 KiB", "1 MiB", "1.5 GiB"]
    assert human_bytes(1000 * 1024) == "1000 KiB"   # not '1e+03 KiB'
    assert human_bytes(1536) == "1.5 KiB"


def test_tick_numbers_are_plain() -> None:
    from dispbench.harness.figures.layout import plain_number

    assert [plain_number(x) for x in (1000, 4096, 0.05, 2.5, 5e-6, 1e-7, 2.5e-4)] == [
        "1000", "4096", "0.05", "2.5", "5×10⁻⁶", "10⁻⁷", "2.5×10⁻⁴"]


def test_gallery_lists_every_page(tmp_path: Path) -> None:
    from dispbench.harness.figures import write_gallery

    out = tmp_path / "figs"
    out.mkdir()
    for stem in ("plot_speed_vs_n", "plot_speed_vs_n_p2", "plot_speed_vs_n_p10"):
        (out / f"{stem}.png").write_bytes(b"png")
    text = write_gallery(out).read_text()
    a, b, c = (text.index(f"({s}.png)") for s in
               ("plot_speed_vs_n", "plot_speed_vs_n_p2", "plot_speed_vs_n_p10"))
    assert a < b < c


def test_plot_edit_is_readable(tmp_path: Path) -> None:
    """plot_edit from a synthetic edit.csv (two scenes, three methods, texture and amplitude
    edits): a non-blank image, no overlapping text, the width bound."""
    rows = []
    for scene in ("torus", "bumpy"):
        for method in ("direct", "hierstore", "pretess"):
            for edit, frac in (("texture 1%", 0.01), ("texture 10%", 0.1),
                               ("texture 100%", 1.0), ("amplitude", 1.0)):
                rows.append({"scene": scene, "method": method, "edit": edit,
                             "fraction": frac, "update_s": 0.01 + frac * 0.2,
                             "prepare_s": 0.3})
    res = tmp_path / "results"
    res.mkdir()
    pd.DataFrame(rows).to_csv(res / "edit.csv", index=False)
    ctx = _ctx(tmp_path, kept_figures=[], dpi=30)
    paths = make_figure("plot_edit", ctx)
    _assert_nonblank(next(p for p in paths if p.suffix == ".png"))
    (fig,) = ctx.kept_figures
    assert not _overlaps(fig)
    assert fig.get_figwidth() <= 12.0
    plt.close(fig)


def test_plot_equal_memory_is_readable(tmp_path: Path) -> None:
    """plot_equal_memory from a synthetic equal_memory.csv (two scenes, three methods, uniform
    and screen, images at two budgets): a page per scene, non-blank, no overlapping text,
    the width bound; without the CSV, ResultsMissing naming the tool."""
    from PIL import Image

    from dispbench.harness.figures.common import ResultsMissing

    res = tmp_path / "results"
    (res / "equal_memory_images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    rows = []

    def image(name: str) -> str:
        Image.fromarray((rng.random((24, 32)) * 255).astype(np.uint8), "L").save(
            res / "equal_memory_images" / name)
        return f"equal_memory_images/{name}"

    for scene in ("bumpy-s0", "pottery-rel0.012"):
        rows.append({"scene": scene, "width": 32, "height": 24, "budget_mib": float("nan"),
                     "method": "direct", "strategy": "reference", "N": "reference",
                     "max_level": 64, "measured_bytes": 1000, "fits": True, "depth_rmse": 0.0,
                     "shade_rmse": 0.0, "image": image(f"{scene}_ref.png")})
        for i, budget in enumerate((16.0, 64.0, 256.0, 1024.0)):
            for method, scale in (("direct", 0.1), ("hierstore", 1.0), ("pretess", 4.0)):
                for strategy in ("uniform", "screen"):
                    err = scale * 0.05 / 2 ** i if method != "direct" else 0.004
                    keep = method != "direct" and strategy == "uniform" and budget in (16, 1024)
                    rows.append({
                        "scene": scene, "width": 32, "height": 24, "budget_mib": budget,
                        "method": method, "strategy": strategy,
                        "N": str(2 ** (i + 2)) if strategy == "uniform" else "screen",
                        "max_level": 2 ** (i + 2), "measured_bytes": int(budget * 2 ** 19),
                        "fits": not (method == "pretess" and i == 3), "depth_rmse": err / 10,
                        "shade_rmse": err,
                        "image": image(f"{scene}_{method}_{budget:g}.png") if keep else ""})
    ctx = _ctx(tmp_path, kept_figures=[], dpi=30)
    with pytest.raises(ResultsMissing, match="equal_memory"):
        make_figure("plot_equal_memory", ctx)
    pd.DataFrame(rows).to_csv(res / "equal_memory.csv", index=False)
    paths = make_figure("plot_equal_memory", ctx)
    pngs = [p for p in paths if p.suffix == ".png"]
    assert [p.stem for p in pngs] == ["plot_equal_memory", "plot_equal_memory_p2"]
    for p in pngs:
        _assert_nonblank(p)
    assert len(ctx.kept_figures) == 2
    for fig in ctx.kept_figures:
        assert not _overlaps(fig)
        assert fig.get_figwidth() <= 12.0
        # Two plots and five images (two methods x two budgets, and the reference).
        assert sum(bool(ax.images) for ax in fig.axes) == 5
        plt.close(fig)
