"""Results never mix silently: rows of another machine, commit or dirty tree stay in runs.csv
but are reported apart; ``dispbench compare``; the typed ``load_results``; and the clear
errors of an empty folder or a selection that matches nothing. Synthetic runs.csv files,
no benchmark run (but the one tiny ``db.bench`` call)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

import dispbench as db
from dispbench.harness import cli, compare, results, tables

HOME = {"host": "vm", "cpu": "Xeon", "git_sha": "aaaa1111", "git_dirty": "false"}
AWAY = {"host": "epyc", "cpu": "AMD EPYC", "git_sha": "bbbb2222", "git_dirty": "false"}


def _row(method: str, n: object, median: float, env: dict[str, str], **kw: object
         ) -> dict[str, object]:
    key = f"{method}-{n}"
    return {"run_key": key, "method": method, "knob": "N", "knob_value": n,
            "params": json.dumps({"N": n, "threads": 1}), "scene": "icosphere",
            "scene_params": "{}", "scene_key": "k", "rayset": "primary",
            "rayset_params": '{"height":128,"width":128}', "n_rays": 16384, "threads": 1,
            "cores": 2, "status": "ok", "trace_s_median": median,
            "trace_s_min": median * 0.98, "trace_s_max": median * 1.02, "repeats": 5,
            "n_common_hits": 9000, "mrays_per_s": 16384 / median / 1e6, "build_s": 0.01,
            "memory_bytes": 1000 * (n if isinstance(n, int) else 1), "micro_triangles": 20,
            "hit_agreement": 1.0, "t_err_p99": 0.0, "suite": "default",
            "date": "2026-01-01T00:00:00Z", "reference": "analytic", **env, **kw}


def _folder(path: Path, rows: list[dict[str, object]]) -> Path:
    results.write_rows(path / "runs.csv", rows)
    return path


def _home_rows() -> list[dict[str, object]]:
    return [_row(m, n, t * n, HOME) for m, t in (("direct", 0.01), ("pretess", 0.002))
            for n in (16, 64)]


def test_other_sets_are_reported_apart_and_never_change_the_tables(tmp_path: Path) -> None:
    res = _folder(tmp_path / "res", _home_rows())
    tables.write_all(res)
    before = {p.name: p.read_text() for p in (res / "tables").glob("*.md")}
    readme_before = (res / "README.md").read_text()
    # Another machine (and commit) runs the same configurations into the same folder...
    for r in [_row(m, n, t * n, AWAY) for m, t in (("direct", 0.02), ("pretess", 0.001))
              for n in (16, 64)] + [_row("direct", 16, 0.5, {**HOME, "git_dirty": "true"})]:
        results.upsert(res / "runs.csv", r)
    rows = results.read_rows(res / "runs.csv")
    assert len(rows) == 9  # kept, not replaced: upsert is per run key and result set
    tables.write_all(res)
    after = {p.name: p.read_text() for p in (res / "tables").glob("*.md")}
    assert after == before  # ... and the folder's tables are the same numbers
    readme = (res / "README.md").read_text()
    main, _, rest = readme.partition("## Other result sets")
    assert main.split("## Gallery")[0] == readme_before.split("## Gallery")[0].replace(
        "one result set (one machine, one commit).",
        "one result set (one machine, one commit); 2 other set(s) in runs.csv are reported "
        "apart at the end.")
    assert "epyc (AMD EPYC), git bbbb2222" in rest and "git aaaa1111 (dirty)" in rest
    assert "epyc" not in main and "AMD" not in main
    slugs = sorted(p.name for p in (res / "tables" / "sets").iterdir())
    assert len(slugs) == 2 and all((res / "tables" / "sets" / s / "speed.md").is_file()
                                   for s in slugs)
    # load_frame (what the figures read) returns the primary set only, unless asked.
    assert set(tables.load_frame(res)["host"]) == {"vm"}
    assert len(tables.load_frame(res, all_sets=True)) == 9


def test_a_pinned_primary_set_survives_a_larger_set(tmp_path: Path) -> None:
    res = _folder(tmp_path / "res", _home_rows()[:1])
    results.write_primary(res, results.set_key(HOME))
    for r in _home_rows():
        results.upsert(res / "runs.csv", {**r, **AWAY})
    assert set(tables.load_frame(res)["host"]) == {"vm"}
    (res / results.PRIMARY_FILE).unlink()  # unpinned: the clean set with the most rows
    assert set(tables.load_frame(res)["host"]) == {"epyc"}


def test_compare_two_folders_with_the_speed_rule(tmp_path: Path, capsys) -> None:
    a = _folder(tmp_path / "a", _home_rows())
    b_rows = [_row("direct", 16, 0.08, AWAY), _row("direct", 64, 0.63, AWAY),
              _row("pretess", 16, 0.032, AWAY, n_rays=100), _row("march", 4, 1.0, AWAY)]
    b = _folder(tmp_path / "b", b_rows)
    text = compare.compare(str(a), str(b))
    assert "matching runs: 3; only in A: 1; only in B: 1" in text
    lines = {ln.split("|")[3].strip() + ln.split("|")[4].strip(): ln
             for ln in text.splitlines() if ln.startswith("| icosphere")}
    assert "B faster" in lines["direct16"] and "| 2 |" in lines["direct16"]  # 0.16 / 0.08
    assert "no measurable difference" in lines["direct64"]  # 0.64 vs 0.63, ranges overlap
    assert "no claim (fewer than 10,000 rays)" in lines["pretess16"]  # 16384 vs 100 rays
    assert cli.main(["compare", str(a), str(b), "--out", str(tmp_path / "c.md")]) == 0
    assert (tmp_path / "c.md").read_text() == text
    # Two sets of one folder, by commit prefix; a selector naming nothing lists the sets.
    for r in b_rows:
        results.upsert(a / "runs.csv", r)
    assert compare.compare(f"{a}@aaaa", f"{a}@bbbb") == text.replace(str(b), str(a))
    with pytest.raises(ValueError, match="names no result set.*epyc-bbbb2222"):
        compare.compare(f"{a}@cccc", str(b))


def test_load_results_types_its_columns_and_reads_old_files(tmp_path: Path) -> None:
    rows = _home_rows() + [_row("direct", "per-face", 0.3, HOME)]
    res = _folder(tmp_path / "res", rows)
    # runs.csv itself types the level as an integer column.
    raw = pd.read_csv(res / "runs.csv")
    assert raw["level"].dtype.kind == "i" and raw["per_face"].dtype == bool
    df = db.load_results(res)
    assert str(df["level"].dtype) == "Int64" and df["per_face"].dtype == bool
    assert df.loc[df["per_face"], "level"].isna().all()
    assert list(df.loc[~df["per_face"] & (df["method"] == "direct"), "level"]) == [16, 64]
    assert df["trace_s_median"].dtype == float and str(df["n_rays"].dtype) == "Int64"
    assert df["params"].iloc[0]["threads"] == 1 and isinstance(df["rayset_params"][0], dict)
    # A file written before the level columns (knob_value only) reads the same.
    old = pd.read_csv(res / "runs.csv", dtype=str, keep_default_na=False).drop(
        columns=["level", "per_face"])
    (tmp_path / "old").mkdir()
    old.to_csv(tmp_path / "old" / "runs.csv", index=False)
    df_old = db.load_results(tmp_path / "old")
    pd.testing.assert_series_equal(df_old["level"], df["level"])
    pd.testing.assert_series_equal(df_old["per_face"], df["per_face"])
    with pytest.raises(ValueError, match="no runs.csv"):
        db.load_results(tmp_path / "nowhere")


def test_bench_from_python_with_a_dict_suite(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    suite = {"defaults": {"repeats": 1, "warmup": 0,
                          "rays": {"primary": {"width": 4, "height": 4}}},
             "sweep": [{"methods": ["direct"], "N": [1, 2], "scenes": ["icosphere"],
                        "raysets": ["primary"], "threads": [1]}]}
    df = db.bench(suite, cache=tmp_path / "cache", N=1)
    assert len(df) == 1 and df["status"][0] == "ok" and df["level"][0] == 1
    # A suite that is not built in writes to a folder of its own, never into results/.
    assert not (tmp_path / "results").exists()
    (folder,) = (tmp_path / "dispbench-results").iterdir()
    assert (folder / "runs.csv").is_file()
    with pytest.raises(ValueError, match="--N 3 matches no run; the suite has --N 1, 2"):
        db.bench(suite, N=3)


def test_empty_folders_and_empty_selections_are_clear_errors(tmp_path: Path, capsys) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["figures", "--results", str(empty)]) == 2
    assert "no " in capsys.readouterr().err and list(empty.iterdir()) == []
    assert cli.main(["bench", "--tables-only", "--results", str(empty)]) == 2
    assert "--tables-only: no runs" in capsys.readouterr().err
    assert list(empty.iterdir()) == []
    assert cli.main(["bench", "--suite", "quick", "--scene", "nosuch", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "--scene nosuch matches no run; the suite has --scene" in err and "icosphere" in err
    assert cli.main(["bench", "--suite", "quick", "--scene", "icosphere", "--threads", "7",
                     "--dry-run"]) == 2
    assert "--threads 7 matches no run" in capsys.readouterr().err
