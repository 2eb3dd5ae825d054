"""The recipe of docs/new-method.md, followed by a test: a C++ method is one folder and one
registry line.

A copy of the source tree gets ``methods/marchcopy/``: ``methods/march/`` copied under the
new name with the renames the recipe lists (the module name in ``NB_MODULE``, the import of it
in ``method.py``, the class's ``name``), and one line in ``BUILTIN``. CMake, configured on the
copy exactly as the package build does (Release, the same nanobind), must find the folder by
itself (no CMake line is added) and build its extension; a fresh interpreter then imports
the copied package, with the already built extensions of the other methods beside their
sources, and the new method passes ``check_method``, the plug-in kit's contract.

Slow (the extension and nanobind compiled from scratch: minutes on two loaded cores):
``make test-slow`` and CI run it, ``make test`` does not.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dispbench.methods import registry

ROOT = Path(__file__).resolve().parents[1]
NEW = "marchcopy"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (ROOT / "CMakeLists.txt").is_file(),
                       reason="needs the source tree (CMakeLists.txt), not an installed wheel"),
]


def _copy_tree(dest: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.so", "*.pyc")
    for folder in ("datasets", "methods", "harness", "dispbench"):
        shutil.copytree(ROOT / folder, dest / folder, ignore=ignore)
    for f in ("CMakeLists.txt", "pyproject.toml"):
        shutil.copy2(ROOT / f, dest / f)


def _add_method(src: Path) -> None:
    """The recipe's steps on the copy: the folder under its new name, the renames, and the one
    registry line."""
    folder = src / "methods" / NEW
    shutil.copytree(src / "methods" / "march", folder)
    bind = folder / "bind.cpp"
    text, n = re.subn(r"NB_MODULE\(_march,", f"NB_MODULE(_{NEW},", bind.read_text())
    assert n == 1, "methods/march/bind.cpp: no NB_MODULE(_march, ...) to rename"
    bind.write_text(text)
    py = folder / "method.py"
    text = py.read_text()
    text, n1 = re.subn(r"from \._march import", f"from ._{NEW} import", text)
    text, n2 = re.subn(r'name: ClassVar\[str\] = "march"', f'name: ClassVar[str] = "{NEW}"', text)
    assert (n1, n2) == (1, 1), "methods/march/method.py: the import or the name moved"
    py.write_text(text)
    reg = src / "methods" / "registry.py"
    text, n = re.subn(r'(\n    "march": "\.march:March",\n)',
                      rf'\1    "{NEW}": ".{NEW}:March",\n', reg.read_text())
    assert n == 1, "methods/registry.py: no BUILTIN line for march to add after"
    reg.write_text(text)


def _built_extensions() -> dict[str, Path]:
    """The compiled modules of this installation, by dotted name (the other methods'
    extensions, placed beside the copied sources so that only the new one is compiled)."""
    names = ["dispbench.datasets._displacement"]
    names += [f"dispbench.methods.{m}._{m}" for m in registry.BUILTIN
              if (ROOT / "methods" / m / "bind.cpp").is_file()]
    out = {}
    for n in names:
        try:
            spec = importlib.util.find_spec(n)
        except ImportError:
            spec = None
        if spec is not None and spec.origin:  # an unavailable method (no Embree) has none
            out[n] = Path(spec.origin)
    return out


def test_a_copied_method_folder_and_one_registry_line_build_and_pass_check_method(
        tmp_path: Path) -> None:
    src = tmp_path / "src"
    _copy_tree(src)
    _add_method(src)
    assert "marchcopy" not in (src / "CMakeLists.txt").read_text()

    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    nb_dir = subprocess.run([sys.executable, "-m", "nanobind", "--cmake_dir"], check=True,
                            capture_output=True, text=True).stdout.strip()
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(src), "-B", str(build), "-G", "Ninja",
                    "-DCMAKE_BUILD_TYPE=Release", f"-Dnanobind_DIR={nb_dir}",
                    f"-DPython_EXECUTABLE={sys.executable}"],
                   check=True, env=env, capture_output=True, text=True)
    # The target exists only if CMake's glob found methods/marchcopy/bind.cpp by itself.
    r = subprocess.run(["cmake", "--build", str(build), "--target", f"_{NEW}"], env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, f"building _{NEW} failed:\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
    built = sorted(build.glob(f"_{NEW}*.so"))
    assert len(built) == 1, f"no _{NEW} extension in {build}"

    # The package as the wheel lays it out (dispbench/{datasets,methods,harness}), over the
    # copy; every extension beside its sources.
    pkg = tmp_path / "pkg" / "dispbench"
    shutil.copytree(src / "dispbench", pkg)
    for floor in ("datasets", "methods", "harness"):
        (pkg / floor).symlink_to(src / floor, target_is_directory=True)
    for name, so in _built_extensions().items():
        shutil.copy2(so, src.joinpath(*name.split(".")[1:-1]) / so.name)
    shutil.copy2(built[0], src / "methods" / NEW / built[0].name)

    # A fresh interpreter that sees the copy first and this environment's dependencies after
    # it (the base interpreter: a venv's editable-install hook would find the checkout).
    import sysconfig

    deps = sysconfig.get_paths()["purelib"]
    code = (
        "import dispbench, sys\n"
        f"assert dispbench.__file__.startswith({str(tmp_path)!r}), dispbench.__file__\n"
        "from dispbench.methods import registry\n"
        f"assert {NEW!r} in registry.names(), registry.names()\n"
        f"from dispbench.methods.{NEW} import _{NEW}\n"
        "from pathlib import Path\n"
        f"assert Path(_{NEW}.__file__).resolve().is_relative_to({str(src.resolve())!r})\n"
        "from dispbench.testing import check_method\n"
        f"check_method({NEW!r})\n"
        "print('check_method passed')\n"
    )
    base = getattr(sys, "_base_executable", sys.executable)
    r = subprocess.run([base, "-s", "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       env={**env, "PYTHONPATH": f"{tmp_path / 'pkg'}{os.pathsep}{deps}"},
                       timeout=900)
    assert r.returncode == 0 and "check_method passed" in r.stdout, (
        f"the copied method failed:\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}")
