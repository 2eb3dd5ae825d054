"""One experiment per row: a suite with two mesh files and two icosphere subdivisions keeps
the four scenes apart in every summary a reader sees (the console summary of ``dispbench
bench``, the generated README, its claims table and the tables), each under a short label.

``summary_texts`` collects every such text of a results folder; figure legends and titles
can be added to it (they group by the same ``scene_label`` column)."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from dispbench.harness import cli, labels, tables
from dispbench.harness.suite import load_suite

SUITE = """
description = "two mesh files and two icosphere subdivisions"
[defaults]
repeats = 1
warmup = 0
[defaults.rays.primary]
width = 8
height = 8
[[sweep]]
methods = ["direct"]
N = [16]
threads = [1]
raysets = ["primary"]
scenes = [
  {{name = "mesh", params = {{path = "{blob}"}}}},
  {{name = "mesh", params = {{path = "{cube}"}}}},
  {{name = "icosphere", params = {{subdivisions = 0}}}},
  {{name = "icosphere", params = {{subdivisions = 1}}}},
]
"""
FOUR = ("blob", "cube", "icosphere(subdivisions=0)", "icosphere(subdivisions=1)")


def summary_texts(results_dir: Path, console: str) -> dict[str, str]:
    """Every summary of a results folder, by name: the console summary printed by
    ``dispbench bench``, the README's headline table and its claims table, and each table
    file. (Figure legends and titles belong here too once the figures are checked.)"""
    readme = (results_dir / "README.md").read_text()
    head = readme.split("## Headline", 1)[1].split("\n## ", 1)[0]
    claims = readme.split("## The paper's claims beside ours", 1)[1].split("\n## ", 1)[0]
    out = {"console": console, "readme headline": head, "claims table": claims}
    for name in ("speed", "build", "memory", "accuracy"):
        out[f"tables/{name}.md"] = (results_dir / "tables" / f"{name}.md").read_text()
    return out


@pytest.fixture(scope="module")
def four_scene_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    import trimesh

    tmp = tmp_path_factory.mktemp("identity")
    # Long paths, as a user's own models have: the labels must not carry them.
    deep = tmp / "models" / "a-rather-long-folder-name-for-models"
    deep.mkdir(parents=True)
    trimesh.creation.icosphere(1).export(deep / "blob.obj")
    trimesh.creation.box().export(deep / "cube.obj")
    suite = tmp / "four.toml"
    suite.write_text(SUITE.format(blob=deep / "blob.obj", cube=deep / "cube.obj"))
    res = tmp / "res"
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = cli.main(["bench", "--suite", str(suite), "--results", str(res), "--cache",
                       str(tmp / "cache"), "--no-progress"])
    assert rc == 0, out.getvalue()
    return res, out.getvalue(), str(suite)


def test_every_summary_keeps_the_four_scenes_apart(four_scene_run) -> None:
    res, console, _ = four_scene_run
    df = tables.load_frame(res)
    assert len(df) == 4 and set(df["status"]) == {"ok"}, df[["scene_label", "reason"]]
    assert sorted(df["scene_label"]) == sorted(FOUR)
    for name, text in summary_texts(res, console).items():
        for label in FOUR:
            assert label in text, (name, label)
        # The registry name alone never stands for a scene.
        assert not re.search(r"(^|[|\n] ?)mesh\b", text), name
    # One console line per scene (the summary's first column is the scene label).
    lines = console.splitlines()
    for label in FOUR:
        assert sum(ln.startswith(label + " ") for ln in lines) == 1, (label, console)
    # One headline row per scene, and the claims sentence names each with its own N range.
    head = summary_texts(res, console)["readme headline"]
    rows = [ln.split("|")[1].strip() for ln in head.splitlines() if ln.startswith("| ")
            and not ln.startswith("| scene")]
    assert sorted(rows) == sorted(FOUR)
    claims = summary_texts(res, console)["claims table"]
    for label in FOUR:
        assert f"{label}: " in claims and claims.count(f"{label}: ") == 1
    # One section per scene in the per-scene tables.
    speed = (res / "tables" / "speed.md").read_text()
    assert sorted(re.findall(r"^## (.+?), primary", speed, re.M)) == sorted(FOUR)


def test_labels_are_short_and_the_readme_says_how_to_reproduce(four_scene_run) -> None:
    res, _, suite = four_scene_run
    df = tables.load_frame(res)
    assert max(len(x) for x in df["scene_label"]) <= labels.MAX_LABEL
    # The progress bar's label names the scene by its label, not by its parameters' JSON.
    for j in load_suite(suite).jobs:
        assert len(j.label()) <= 60 and "{" not in j.label(), j.label()
    readme = (res / "README.md").read_text()
    assert f"`dispbench bench --suite {suite} --results {res}`" in readme


def _rows(**over: object) -> dict[str, object]:
    base = {"run_key": "k", "method": "direct", "knob": "N", "knob_value": "4",
            "params": "{}", "scene": "mesh", "scene_params": "{}", "scene_key": "a",
            "rayset": "primary", "rayset_params": '{"height":8,"width":8}', "threads": "1",
            "status": "ok", "date": "2026-01-01T00:00:00Z", "host": "h", "cpu": "c",
            "git_sha": "s", "git_dirty": "false"}
    return {**base, **over}


def test_labels_break_ties_with_a_short_hash_and_keep_failures_in_their_scene() -> None:
    rows = [_rows(run_key="1", scene_params='{"path":"/a/torus.obj"}', scene_key="k1"),
            _rows(run_key="2", scene_params='{"path":"/b/torus.obj"}', scene_key="k2"),
            # The same file edited between runs: another content key, another experiment.
            _rows(run_key="3", scene_params='{"path":"/b/torus.obj"}', scene_key="k3"),
            # A run that failed before loading its scene has no key: it joins its scene.
            _rows(run_key="4", scene="icosphere", scene_params='{"subdivisions":2}',
                  scene_key="", status="error"),
            _rows(run_key="5", scene="icosphere", scene_params='{"subdivisions":2}',
                  scene_key="k5"),
            _rows(run_key="6", scene="icosphere", scene_params="{}", scene_key="k6",
                  rayset_params='{"height":8,"order":"tiles","width":8}'),
            _rows(run_key="7", scene="icosphere", scene_params="{}", scene_key="k6")]
    df = tables.prepare_frame(pd.DataFrame(rows)).set_index("run_key")
    lab = df["scene_label"]
    assert len({lab["1"], lab["2"], lab["3"]}) == 3
    assert all(lab[k].startswith("torus #") and len(lab[k]) <= labels.MAX_LABEL
               for k in "123")
    assert lab["4"] == lab["5"] == "icosphere(subdivisions=2)"
    assert lab["6"] == lab["7"] == "icosphere"
    # Two primary sets of one size differ by their order: the label says so.
    assert df.loc["6", "rayset_label"] != df.loc["7", "rayset_label"]
    assert "order=tiles" in df.loc["6", "rayset_label"]
