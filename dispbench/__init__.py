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

from .harness import api as _api
from .harness.api import *  # noqa: F403 (the facade re-exports the public API)

__version__ = "0.1.0"
__all__ = list(_api.__all__)
