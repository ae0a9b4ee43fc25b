"""Build of the shapecomp Python package: the metadata is in pyproject.toml; this file adds
the one step setuptools cannot describe, putting the C library and its header inside the
package.

The library is ``SHAPECOMP_LIB`` when that names a built ``libshapecomp`` (the test command
passes the one it built), otherwise it is built here with ``cargo build --release --lib``
from the repository this directory belongs to (``CARGO_TARGET_DIR`` is honoured). The
header is the repository's ``include/shapecomp.h``, from which the package declares every
C type and function at import. The wheel is tagged for this platform (it holds a native
library) but for any Python 3 (the library is loaded with ctypes, not linked to Python).
"""

import os
import shutil
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:  # setuptools < 70.1
    from wheel.bdist_wheel import bdist_wheel

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
LIBRARY_NAME = {"darwin": "libshapecomp.dylib", "win32": "shapecomp.dll"}.get(sys.platform, "libshapecomp.so")


def library():
    given = os.environ.get("SHAPECOMP_LIB")
    if given:
        if not os.path.isfile(given):
            raise SystemExit(f"SHAPECOMP_LIB={given} is not a file")
        return given
    manifest = os.path.join(REPO, "Cargo.toml")
    if not os.path.isfile(manifest):
        raise SystemExit(f"no {manifest}: build from the shapecomp repository (pip install ./python) "
                         "or set SHAPECOMP_LIB to a built libshapecomp")
    target = os.environ.get("CARGO_TARGET_DIR") or os.path.join(REPO, "target")
    if not os.path.isabs(target):
        target = os.path.join(REPO, target)
    subprocess.run(["cargo", "build", "--release", "--lib", "--manifest-path", manifest], check=True,
                   env=dict(os.environ, CARGO_TARGET_DIR=target))
    return os.path.join(target, "release", LIBRARY_NAME)


class BuildPy(build_py):
    def run(self):
        super().run()
        dest = os.path.join(self.build_lib, "shapecomp")
        os.makedirs(dest, exist_ok=True)
        shutil.copy2(library(), os.path.join(dest, LIBRARY_NAME))
        shutil.copy2(os.path.join(REPO, "include", "shapecomp.h"), os.path.join(dest, "shapecomp.h"))


class BdistWheel(bdist_wheel):
    def finalize_options(self):
        super().finalize_options()
        self.root_is_pure = False

    def get_tag(self):
        _, _, platform = super().get_tag()
        return "py3", "none", platform


setup(cmdclass={"build_py": BuildPy, "bdist_wheel": BdistWheel})
