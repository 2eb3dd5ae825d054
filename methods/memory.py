"""The one memory guard of the methods: estimate before allocating, refuse before building.

A method whose prepared state grows with N^2 (stored grid heights, tessellated faces) or with
a node budget (hier's quadtree) computes the peak bytes of its ``prepare`` from the levels and
its parameters alone (O(F), nothing allocated) and calls ``guard`` before building anything::

    from ..memory import guard
    guard(estimate, "hier: the quadtree at N = 32767", "lower N, or lower budget")

``guard`` compares the estimate with ``available_bytes()`` (``MemAvailable`` of /proc/meminfo:
what a new allocation can take without swapping) and raises ``InsufficientMemoryError`` (a
``MemoryError``) naming both numbers and the hint. Tests make a machine small by
monkeypatching ``dispbench.methods.memory.available_bytes``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

GIB = 2**30


def available_bytes() -> int:
    """Memory available to a new allocation: MemAvailable, else free physical pages."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))


def format_bytes(n: int) -> str:
    """``n`` bytes as GiB with the exact count: ``1.50 GiB (1,610,612,736 bytes)``."""
    return f"{n / GIB:.2f} GiB ({n:,} bytes)"


class InsufficientMemoryError(MemoryError):
    """A configuration whose estimated peak exceeds the available memory; refused before
    anything is allocated. ``need`` and ``available`` are in bytes."""

    def __init__(self, what: str, need: int, available: int, hint: str) -> None:
        self.what, self.need, self.available, self.hint = what, int(need), int(available), hint
        super().__init__(
            f"{what} needs an estimated {format_bytes(self.need)} but only "
            f"{format_bytes(self.available)} is available; {hint}")


def level_text(levels: Any) -> str:
    """``N = 64``, or ``N up to 64 (per face)``: a guard message's name for the levels."""
    n = np.asarray(levels)
    top = int(n.max(initial=0))
    return f"N = {top}" if n.size and int(n.min()) == top else f"N up to {top} (per face)"


def guard(estimate_bytes: int, what: str, hint: str, available: int | None = None,
          error: type[InsufficientMemoryError] = InsufficientMemoryError) -> int:
    """Raise ``error`` (an ``InsufficientMemoryError``) if ``estimate_bytes`` exceeds
    ``available`` (default: ``available_bytes()`` now); returns the estimate.

    ``what`` names the method and what it would allocate (``"hier at N = 4096 (its quadtree
    and the build's peak)"``: the subject of "needs an estimated ..."), ``hint`` says what to
    change (``"lower N"``); both appear in the message with the two byte counts."""
    need = int(estimate_bytes)
    have = available_bytes() if available is None else int(available)
    if need > have:
        raise error(what, need, have, hint)
    return need
