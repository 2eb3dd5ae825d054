"""``march``: a fair fixed-step ray march inside the shells, in C++
(methods/core/include/dispbench/march.hpp)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod, require_scene
from ._march import MarchTracer

# Smallest step accepted, relative to the scene's size. Any step is bounded in C++ too
# (march.hpp: kMaxSteps samples per interval, counted in stats["capped"]).
MIN_REL_STEP = 1e-9


class March(CoreTracerMethod):
    """Steps through each crossed shell and finds the continuous surface's first crossing."""

    name: ClassVar[str] = "march"
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#2ca02c", "marker": "^", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3}
    work_counters: ClassVar[tuple[str, ...]] = ("steps",)
    crossover_role: ClassVar[str | None] = "displaced"
    leak_benchmark: ClassVar[bool] = True
    counter_names: ClassVar[tuple[str, ...]] = ("steps", "evals", "shells")
    stat_names: ClassVar[tuple[str, ...]] = ("fallbacks", "unbracketed", "rejected", "capped")
    description: ClassVar[str] = (
        "fixed-step ray march of the continuous displaced surface inside per-face shells"
    )
    params: ClassVar[dict[str, str]] = {
        "N": "detail level: the step is one level-N cell width, mean edge / N "
             "(int, or one per face)",
        "step": "step length in world units, overriding N (float > 0, or None)",
        "refine": "bracketed secant (Illinois) iterations after a sign change (int >= 0)",
        "jitter": "offset each ray's first step by a seeded per-ray hash (bool)",
        "seed": "seed of the jitter hash (int >= 0)",
        "threads": "worker threads (0 = all cores)",
    }
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = (
        {"N": 0}, {"step": -1.0}, {"refine": -1}, {"jitter": "yes"}, {"seed": -1})
    # The limit surface, not the level-N one: closest to direct at a fine level (measured on
    # the kit's rays against N = 256: hit/miss 0.9983, t p99 5.7e-6 of the scene size,
    # barycentrics p99 1.4e-5, normals p99 0.15 degrees, the level-256 facets' own tilt). A
    # root at exactly t_min may fall on either side of it (closed_interval False).
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": {"N": 256}, "hit_agreement": 0.995, "t_rel_p99": 5e-5,
        "bary_p99": 1e-4, "normal_deg_p99": 0.5, "closed_interval": False}

    def __init__(
        self,
        N: Any = 16,
        step: Any = None,
        refine: Any = 8,
        jitter: Any = False,
        seed: Any = 0,
        threads: int = 0,
        **unknown: Any,
    ) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        self.step = _check_step(step)
        self.refine = _check_int("refine", refine, 0, 1 << 20)
        if not isinstance(jitter, (bool, np.bool_)):
            raise ValueError(f"jitter: must be a bool, got {jitter!r}")
        self.jitter = bool(jitter)
        self.seed = _check_int("seed", seed, 0, (1 << 64) - 1)
        self._tracer: MarchTracer | None = None

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        require_scene(self.name, scene)
        if self.step is not None and self.step < MIN_REL_STEP * scene.size:
            raise ValueError(
                f"step: {self.step:g} is below {MIN_REL_STEP:g} of the scene's size "
                f"({scene.size:g}); such a march would take more than 1e9 samples per ray"
            )
        # Nothing is tessellated; the build stats report the level-N count it is matched to,
        # as direct does.
        self._build(scene, MarchTracer, step=0.0 if self.step is None else self.step,
                    refine=self.refine, jitter=self.jitter, seed=self.seed)
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "step": self.step, "refine": self.refine,
                "jitter": self.jitter, "seed": self.seed}


def _check_step(step: Any) -> float | None:
    if step is None:
        return None
    if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, float, np.number)):
        raise ValueError(f"step: must be a float > 0 or None, got {step!r}")
    s = float(step)
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"step: must be a finite float > 0 or None, got {step!r}")
    return s


def _check_int(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got {v!r}")
    if not lo <= int(v) <= hi:
        raise ValueError(f"{name}: must be in [{lo}, {hi}], got {v}")
    return int(v)
