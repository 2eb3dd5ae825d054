"""What the three native Embree 3 methods (``embree``, ``embreegrid``, ``embreesubdiv``)
share: loading their extension (built only where the system Embree 3 is installed), the
unavailable state without it, their parameters (packet size, build quality, scene flags), the
memory guard and the trace call.

Each method's extension links the system Embree 3 (Debian/Ubuntu ``libembree-dev``, 3.13.5 on
Debian bookworm; ``find_package(embree 3)`` in CMakeLists.txt). Where it was not built, the
method class still registers, with ``available = False`` and ``unavailable_reason`` naming
the install command: ``dispbench list`` shows it, ``db.method(...)`` raises
``MethodUnavailableError``, the runner writes an ``unavailable`` row and the tests skip.
``DISPBENCH_DISABLE_EMBREE=1`` makes them unavailable on purpose (to check the harness
without Embree on a machine that has it).

Threads. ``threads`` std::threads trace the rays (the GIL released), in chunks of 256
consecutive rays; a packet holds consecutive rays of a chunk, in their given order. Embree's
BVH build (and embreesubdiv's tessellation) runs on Embree's own TBB threads: all cores,
whatever ``threads`` says, as for ``pretess``.
"""

from __future__ import annotations

import importlib
import os
import time
from types import ModuleType
from typing import Any, ClassVar

import numpy as np

from ...datasets import Rays, Scene
from ..base import BuildStats, Hits, LevelMethod, check_ray_reach, core_tracer_args
from ..memory import InsufficientMemoryError, available_bytes, guard
from ..registry import MethodUnavailableError

INSTALL_COMMAND = "apt-get install libembree-dev"
DISABLE_ENV = "DISPBENCH_DISABLE_EMBREE"
PACKETS = (1, 4, 8, 16)
QUALITIES = {"low": 0, "medium": 1, "high": 2}
# Embree's largest subdivision edge level (larger levels are clamped by Embree).
MAX_EDGE_LEVEL = 4096


def load_extension(package: str, module: str) -> tuple[ModuleType | None, str]:
    """The compiled extension ``package.module``, or None and why it is unavailable."""
    if os.environ.get(DISABLE_ENV, "") not in ("", "0"):
        return None, (f"disabled by {DISABLE_ENV}={os.environ[DISABLE_ENV]}; unset it to use "
                      "the system Embree 3")
    try:
        return importlib.import_module(f".{module}", package), ""
    except ImportError as e:
        return None, (f"the system Embree 3 library was not found when dispbench was built "
                      f"({type(e).__name__}: {e}); install it with `{INSTALL_COMMAND}` "
                      "(Debian/Ubuntu, as root) and rebuild (`make setup`)")


def embree_version(ext: ModuleType | None) -> str:
    """The version of the Embree library ``ext`` is linked against ("" without it)."""
    return "" if ext is None else str(ext.embree_version())


# Ray origins and scene centres beyond this many scene sizes lose more than 2^-14 of the scene
# in the float32 world image these methods trace.
NATIVE_MAX_RADII = 2.0**10


class EmbreeMemoryError(InsufficientMemoryError):
    """A native Embree configuration does not fit in the available memory (the shared
    guard's error, methods/memory.py)."""


class NativeEmbreeMethod(LevelMethod):
    """The common part of the native Embree methods; subclasses set ``_ext`` (the loaded
    extension or None), ``_tracer_class`` (its tracer's name) and ``_refines`` (whether the
    method takes ``refine_t``)."""

    _ext: ClassVar[ModuleType | None] = None
    _tracer_class: ClassVar[str] = ""
    _refines: ClassVar[bool] = True
    # Set by each subclass from its extension (registry.unavailable_reason reads them).
    available: ClassVar[bool] = False
    unavailable_reason: ClassVar[str] = ""
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = (
        *LevelMethod.bad_params, {"packet": 2}, {"packet": "16"}, {"quality": "best"},
        {"robust": 1}, {"compact": "no"})
    common_params: ClassVar[dict[str, str]] = {
        **LevelMethod.params,
        "packet": "rays per Embree call: 1 (rtcIntersect1) or 4, 8, 16 (rtcIntersect4/8/16 "
                  "on consecutive rays in their given order)",
        "quality": "BVH build quality: 'low', 'medium' or 'high' (rtcSetSceneBuildQuality)",
        "robust": "RTC_SCENE_FLAG_ROBUST (bool; Embree's more watertight, slower traversal)",
        "compact": "RTC_SCENE_FLAG_COMPACT (bool; smaller BVH, slower traversal)",
    }

    def __init__(self, N: Any = 16, threads: int = 0, packet: Any = 1, quality: Any = "high",
                 robust: Any = True, compact: Any = False, **unknown: Any) -> None:
        if not self.available:
            raise MethodUnavailableError(f"{self.name}: unavailable: {self.unavailable_reason}")
        refine_t = unknown.pop("refine_t", True) if self._refines else True
        super().__init__(N=N, threads=threads, **unknown)
        if isinstance(packet, (bool, np.bool_)) or not isinstance(packet, (int, np.integer)) \
                or int(packet) not in PACKETS:
            raise ValueError(f"packet: must be one of {PACKETS}, got {packet!r}")
        self.packet = int(packet)
        if not isinstance(quality, str) or quality not in QUALITIES:
            raise ValueError(f"quality: must be one of {sorted(QUALITIES)}, got {quality!r}")
        self.quality = quality
        for key, v in (("robust", robust), ("compact", compact), ("refine_t", refine_t)):
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"{key}: must be a bool, got {v!r}")
        self.robust, self.compact, self.refine_t = bool(robust), bool(compact), bool(refine_t)
        self._tracer: Any = None
        self._micro = 0

    # The kernel's extra constructor arguments after the scene flags and quality.
    def _kernel_args(self, levels: np.ndarray) -> dict[str, Any]:
        return {"refine_t": self.refine_t}

    # Bytes our own arrays take during the build, outside Embree's monitor (0 by default).
    def _own_build_bytes(self, levels: np.ndarray, scene: Scene) -> int:
        return 0

    def _build_extra(self) -> dict[str, Any]:
        return {}

    def prepare(self, scene: Scene) -> BuildStats:
        """Build the Embree scene (and its BVH: rtcCommitScene), all timed here. A scene whose
        float32 world image cannot hold it (its extent outside 2^-60 .. 2^60, or its centre
        farther than 2^10 of its sizes from the origin) is refused: Embree's triangles are its
        float32 rounding in world coordinates (docs/embree.md, "Rays, the interval and
        precision")."""
        t0 = time.perf_counter()
        levels = self.levels(scene)
        lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
        centre = float(np.abs(0.5 * lo + 0.5 * hi).max())
        if not (2.0**-60 <= scene.size <= 2.0**60) or centre > NATIVE_MAX_RADII * scene.size:
            raise ValueError(
                f"scene: {self.name} takes world coordinates in float32: a scene of size "
                f"{scene.size:.3g} centred {centre:.3g} from the origin is outside what it "
                "holds (size 2^-60 .. 2^60, centre within 2^10 sizes); use pretess, which "
                "traces in a frame centred on the scene")
        own = self._own_build_bytes(levels, scene)
        have = available_bytes()
        guard(own, f"{self.name}: the build's own arrays", "lower N", available=have,
              error=EmbreeMemoryError)
        tracer_cls = getattr(self._ext, self._tracer_class)
        try:
            self._tracer = tracer_cls(
                **core_tracer_args(scene, levels), robust=self.robust, compact=self.compact,
                quality=QUALITIES[self.quality], **self._kernel_args(levels),
                budget_bytes=int(have - own), build_threads=self.threads)
        except MemoryError as e:
            # Embree's monitor refused an allocation past the budget: it needs more than that.
            raise EmbreeMemoryError(f"{self.name}: Embree's build", have - own + 1, have - own,
                                    "lower N (Embree's memory monitor refused an allocation)"
                                    ) from e
        self.scene = scene
        self._micro = int(np.sum(levels.astype(np.int64) ** 2))
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro, extra={
            "embree_bytes": int(self._tracer.embree_bytes()),
            "embree_peak_bytes": int(self._tracer.embree_peak_bytes()),
            "embree_version": embree_version(self._ext), **self._build_extra()})

    def _trace(self, rays: Rays) -> Hits:
        assert self._tracer is not None
        # Embree sees world coordinates in float32 here (no scene-centred frame, unlike
        # pretess): a ray from beyond 2^10 scene radii has a float32 origin rounded by more
        # than 2^-14 of the scene, and is refused rather than traced to a wrong face.
        check_ray_reach(self.name, self.scene, rays, NATIVE_MAX_RADII, "a float32 origin")
        t0 = np.ascontiguousarray(rays.t_min, np.float64)
        bad = np.flatnonzero(~np.isfinite(t0))
        if bad.size:
            raise ValueError(
                f"t_min: {self.name} needs a finite t_min (Embree's ray starts there), ray "
                f"{bad[0]} has {t0[bad[0]]}")
        r = self._tracer.trace(rays.origins, rays.directions, t0, rays.t_max, self.threads,
                               self.packet)
        stats: dict[str, Any] = {k: int(r[k]) for k in ("retraced", "dropped_below_t_min",
                                                         "degenerate")}
        if self._refines and self.refine_t:
            # The optional precision step, timed apart in C++ (docs/timing.md).
            stats["refine_s"] = float(r["refine_s"])
        return Hits(t=r["t"], prim=r["prim"], bary=r["bary"], normal=r["normal"], stats=stats)

    def memory_bytes(self) -> int:
        """Embree's bytes as its memory monitor counts them, plus the scene and our mapping
        arrays."""
        return 0 if self._tracer is None else int(self._tracer.memory_bytes())

    def config(self) -> dict[str, Any]:
        out = {**super().config(), "packet": self.packet, "quality": self.quality,
               "robust": self.robust, "compact": self.compact}
        if self._refines:
            out["refine_t"] = self.refine_t
        return out


def describe(text: str, ext: ModuleType | None, reason: str) -> str:
    """A method's description, saying so when it is unavailable (``dispbench list``)."""
    if ext is None:
        return f"{text} [UNAVAILABLE: {reason}]"
    return f"{text} (Embree {embree_version(ext)})"
