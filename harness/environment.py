"""The environment of a results row, computed in one place: library versions (numpy, trimesh,
embreex and the Embree 4 it bundles for ``pretess``, the system Embree 3 of the native Embree
methods), how the C++ core was compiled, the OS, RAM and CPU.

``environment()`` is what the benchmark worker records in every row (column ``environment``,
JSON); ``machine()`` the short identity columns (host, cpu, cores, python).
"""

from __future__ import annotations

import ctypes
import functools
import importlib.metadata as md
import os
import platform
import socket
from pathlib import Path
from typing import Any


def _version(dist: str) -> str:
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return ""


def cpu_model() -> str:
    """The CPU model name (Linux /proc/cpuinfo, else platform)."""
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


@functools.cache
def _cpuinfo() -> dict[str, str]:
    # The first processor's block of /proc/cpuinfo (Linux); empty elsewhere. py-cpuinfo would
    # take a second per call (it starts a subprocess), once per worker process.
    out: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if not line.strip():
                break
            k, _, v = line.partition(":")
            out[k.strip()] = v.strip()
    except OSError:
        pass
    return out


@functools.cache
def embree_version() -> str:
    """The version of the Embree library that embreex loads (asked through Embree's C API)."""
    try:
        import embreex

        libs = Path(embreex.__file__).parent.parent / "embreex.libs"
        lib_path = next(iter(sorted(libs.glob("libembree*.so*"))), None)
        lib = ctypes.CDLL(str(lib_path)) if lib_path else ctypes.CDLL("libembree4.so.4")
        lib.rtcNewDevice.restype = ctypes.c_void_p
        lib.rtcNewDevice.argtypes = [ctypes.c_char_p]
        lib.rtcGetDeviceProperty.restype = ctypes.c_ssize_t
        lib.rtcGetDeviceProperty.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.rtcReleaseDevice.argtypes = [ctypes.c_void_p]
        dev = lib.rtcNewDevice(b"threads=1")
        if not dev:
            return ""
        v = int(lib.rtcGetDeviceProperty(dev, 0))  # RTC_DEVICE_PROPERTY_VERSION
        lib.rtcReleaseDevice(dev)
        return f"{v // 10000}.{v // 100 % 100}.{v % 100}"
    except (OSError, AttributeError, ImportError, StopIteration):
        return ""


@functools.cache
def native_embree_version() -> str:
    """The version of the system Embree 3 that the native methods (``embree``,
    ``embreegrid``, ``embreesubdiv``) link against, asked through its C API ("" if it is not
    installed)."""
    try:
        lib = ctypes.CDLL("libembree3.so.3")
        lib.rtcNewDevice.restype = ctypes.c_void_p
        lib.rtcNewDevice.argtypes = [ctypes.c_char_p]
        lib.rtcGetDeviceProperty.restype = ctypes.c_ssize_t
        lib.rtcGetDeviceProperty.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.rtcReleaseDevice.argtypes = [ctypes.c_void_p]
        dev = lib.rtcNewDevice(b"threads=1,verbose=0")
        if not dev:
            return ""
        v = int(lib.rtcGetDeviceProperty(dev, 0))  # RTC_DEVICE_PROPERTY_VERSION
        lib.rtcReleaseDevice(dev)
        return f"{v // 10000}.{v // 100 % 100}.{v % 100}"
    except (OSError, AttributeError):
        return ""


def machine() -> dict[str, Any]:
    """The short identity columns of a row: host, CPU model, cores, Python version."""
    return {"host": socket.gethostname(), "cpu": cpu_model(), "cores": os.cpu_count() or 1,
            "python": platform.python_version()}


@functools.cache
def environment() -> dict[str, Any]:
    """Versions, compiler and flags of the C++ core, OS, RAM, CPU model and flags."""
    import numpy
    import psutil

    from ..datasets import _displacement

    build = dict(_displacement.build_info())
    info = _cpuinfo()
    return {
        "numpy": numpy.__version__, "trimesh": _version("trimesh"),
        "embreex": _version("embreex"), "embree": embree_version(),
        "embree_native": native_embree_version(),
        "dispbench": _version("dispbench"),
        "cxx_compiler": build.get("compiler", ""), "cxx_flags": build.get("flags", ""),
        "os": platform.platform(), "ram_bytes": int(psutil.virtual_memory().total),
        "cpu": cpu_model(), "cpu_flags": info.get("flags", ""),
        "logical_cpus": os.cpu_count() or 1,
    }
