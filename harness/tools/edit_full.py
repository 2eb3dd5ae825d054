"""The paper suite's edit-latency table: ``harness/tools/edit.py`` with ``--full`` (the
icosphere, bumpy, a textured own mesh and the terrain; every method). The paper suite runs it
(``tools = ["edit_full"]``), writing ``<results>/edit_full.md`` and ``edit_full.csv``."""

from __future__ import annotations

import sys

from .edit import main as edit_main


def main(argv: list[str] | None = None) -> int:
    """``edit.main`` with ``--full`` (other arguments passed on)."""
    return edit_main(["--full", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
