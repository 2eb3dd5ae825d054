"""Every committed results row names a clean commit that is an ancestor of HEAD: the
committed results/ come from a clean commit of main (docs/results.md)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from dispbench.harness import results

ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                          timeout=30)


def _committed_csvs() -> list[Path]:
    out = _git("ls-files", "--", "results")
    if out.returncode != 0:
        return []
    return sorted(ROOT / p for p in out.stdout.split() if p.endswith("runs.csv"))


@pytest.mark.skipif(_git("rev-parse", "HEAD").returncode != 0, reason="not a git checkout")
def test_committed_rows_name_clean_ancestor_commits() -> None:
    csvs = _committed_csvs()
    assert csvs, "no committed results/**/runs.csv"
    bad: list[str] = []
    ancestors: dict[str, bool] = {}
    for p in csvs:
        for r in results.read_rows(p):
            sha = r.get("git_sha", "")
            if sha not in ancestors:
                ancestors[sha] = bool(sha) and _git("merge-base", "--is-ancestor", sha,
                                                    "HEAD").returncode == 0
            if r.get("git_dirty") != "false" or not ancestors[sha]:
                bad.append(f"{p.relative_to(ROOT)}: {r.get('run_key')} git {sha or '?'} "
                           f"dirty={r.get('git_dirty') or '?'}")
    assert not bad, f"{len(bad)} committed row(s) not from a clean ancestor: {bad[:3]}"
