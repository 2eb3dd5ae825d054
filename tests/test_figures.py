"""The renderer and the figures: every figure function writes a non-blank image from a tiny
fixture; the renderer is deterministic by seed; missing inputs give errors naming what to run."""

from __future__ import annotations

import csv
import json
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
                            "scene": scene, "scene_key": "0123abcd", "rayset": rayset,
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
def _capture(monkeypatch: pytest.MonkeyPatch) -> list:
    from dispbench.harness.figures import plots

    figs: list = []

    def keep(fig, name, ctx):
        figs.append(fig)
        return [Path(ctx.out_dir) / f"{name}.png"]

    monkeypatch.setattr(plots, "save_figure", keep)
    return figs


def test_plots_say_how_many_rows_they_draw(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    _write_runs(tmp_path)
    figs = _capture(monkeypatch)
    ctx = _ctx(tmp_path)
    make_figure("plot_speed_vs_n", ctx)
    n = len(pd.read_csv(ctx.runs_csv))
    note = next(x for x in ctx.notes if x.startswith("plot_speed_vs_n"))
    assert f"Drawn: {n - 1} of {n} rows of runs.csv; not drawn: 1 oom." in note
    legend = figs[0].legends[0]
    labels = {t.get_text() for t in legend.get_texts()}
    # Both thread counts are drawn, none dropped in favour of the largest.
    assert {"direct, 1 thread", "direct, 2 threads"} <= labels
    assert legend.get_title().get_text().startswith("Drawn:")  # on the figure, not a log


def test_cells_nodes_plot_counts_what_it_leaves_out(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """pretess (no work counters), a per-face row and a hier row missing its node counter are
    each counted under the figure; every other row is drawn, at both thread counts."""
    import json

    from dispbench.harness.figures import plot_cells_nodes

    monkeypatch.setattr(plot_cells_nodes, "save_figure",
                        lambda fig, name, ctx: [Path(ctx.out_dir) / f"{name}.png"])
    rows = []
    for N in (16, 64, 256):
        for th in (1, 2):
            common = {"knob": "N", "knob_value": N, "params": json.dumps({"N": N}),
                      "scene": "icosphere", "rayset": "primary", "status": "ok", "threads": th}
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
