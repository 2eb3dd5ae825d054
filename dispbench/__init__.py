"""dispbench: a benchmark harness for ray tracing displacement-mapped triangle meshes.

The public API::

    import dispbench as db
    scene = db.scene("icosphere")
    m = db.method("direct", N=16, threads=2)
    m.prepare(scene)
    hits = m.trace(origins, directions)

Layers (no import runs upward): ``dispbench.datasets`` (data) < ``dispbench.methods``
(algorithms) < ``dispbench.harness`` (API, references, runner, metrics, figures, CLI).
"""

from .harness.api import (
    BuildStats,
    Camera,
    Hits,
    Method,
    Rays,
    Scene,
    method,
    method_names,
    register,
    scene,
    scene_names,
)

__version__ = "0.1.0"

__all__ = [
    "BuildStats",
    "Camera",
    "Hits",
    "Method",
    "Rays",
    "Scene",
    "method",
    "method_names",
    "register",
    "scene",
    "scene_names",
]
