"""Checks of a suite's fields when the suite is read (``suite.load_suite``), before anything
runs: every scene, ray set and method of a sweep with its parameters, through the same checks
that the generators and methods apply when they are called (``datasets/validation.py``), so
that a bad count or seed is a ValueError naming the sweep, the field and the value instead of
a numpy error in the middle of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def read_suite_text(path: Path) -> str:
    """The text of a suite file; a file that is not UTF-8 text (a binary file given by
    mistake) is a ValueError naming it."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"suite {path}: not a UTF-8 text file (byte 0x{data[e.start]:02x} at "
                         f"offset {e.start}); a suite is a TOML file") from None


def check_sweep(i: int, methods: list[Any], scenes: list[Any], raysets: list[Any],
                rays: dict[str, Any]) -> None:
    """The methods, scenes and ray sets (``suite.Named``) of sweep ``i``, with the ray-set
    parameters ``rays`` (the merged ``[defaults.rays]`` and ``[sweep.rays]`` tables) under
    the ray sets' own."""
    from ..datasets.raysets import RAYSETS, check_rayset_params
    from ..datasets.scenes import SCENES
    from ..datasets.validation import check_params
    from ..methods import registry

    where = f"sweep {i}: "
    for name, params in rays.items():
        if name in RAYSETS:
            check_rayset_params(name, params, f"{where}rays.{name}")
    for rs in raysets:
        if rs.name not in RAYSETS:
            raise ValueError(f"{where}unknown ray set {rs.name!r}; known: {', '.join(RAYSETS)}")
        check_rayset_params(rs.name, {**rays.get(rs.name, {}), **rs.params},
                            f"{where}ray set {rs.name!r}")
    for sc in scenes:
        if sc.name not in SCENES:
            raise ValueError(f"{where}unknown scene {sc.name!r}; known: "
                             f"{', '.join(sorted(SCENES))}")
        check_params(f"{where}scene {sc.name!r}", SCENES[sc.name], sc.params)
    for m in methods:
        # Constructing a method only validates its parameters (the build is prepare's).
        params = {k: v for k, v in m.params.items() if k != "threads"}
        try:
            registry.create(m.name, threads=1, **params)
        except ValueError as e:
            raise ValueError(f"{where}method {m.name!r}: {e}") from None
