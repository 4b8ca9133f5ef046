"""`cmake --install` puts a module that imports from the prefix alone (its RPATH finds the installed libraries)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest


def test_installed_module_imports_from_its_prefix(tmp_path):
    build, cmake = os.environ.get("REWAM_BUILD_DIR"), os.environ.get("REWAM_CMAKE")
    if not build or not cmake:
        pytest.skip("REWAM_BUILD_DIR / REWAM_CMAKE not set (ctest sets them)")
    prefix = tmp_path / "prefix"
    p = subprocess.run([cmake, "--install", build, "--prefix", str(prefix)], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    modules = list(prefix.rglob("rewam.*.so"))
    assert len(modules) == 1, modules
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "PYTHONPATH": str(modules[0].parent)}
    code = "import rewam; print(rewam.__file__); print(' '.join(rewam.backends()))"
    p = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    where, backends = p.stdout.strip().splitlines()
    assert Path(where).resolve() == modules[0].resolve()
    assert "ceres" in backends.split()
    # The libraries come from the prefix, not the build tree.
    ldd = subprocess.run(["ldd", str(modules[0])], capture_output=True, text=True).stdout
    lib = next(line for line in ldd.splitlines() if "librewam_refine" in line)
    assert str(prefix) in lib, lib
