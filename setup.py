"""Build mrtool's native kernels: every ``mrtool/_native/<name>.c`` is the extension module
``mrtool._native.<name>`` (issue 14: ahead-of-time kernels, no compile at first run).

Everything else about the package is in pyproject.toml. The C sources need only Python's headers
(arrays cross the boundary through the buffer protocol, so numpy is not a build dependency) and a
C99 compiler. OpenMP is used when the compiler has it (``-fopenmp``: GCC, Clang with libomp); the
kernels then run their outer loops on the thread count mrtool passes in, and serially without it.
docs/architecture.md, "Native kernels".
"""

from __future__ import annotations

import glob
import os
import shutil
import tempfile

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

NATIVE_DIR = os.path.join("mrtool", "_native")
# -O3 for the vectorizer; no -ffast-math: the kernels rely on IEEE NaN/inf handling and the
# accuracy tables assume exact rounding. -fno-math-errno lets sqrt/floor inline.
COMPILE_ARGS = ["-O3", "-std=c99", "-fno-math-errno", "-Wall", "-Wno-unknown-pragmas"]


def _native_extensions() -> list[Extension]:
    sources = sorted(glob.glob(os.path.join(NATIVE_DIR, "*.c")))
    headers = sorted(glob.glob(os.path.join(NATIVE_DIR, "*.h")))
    return [Extension(f"mrtool._native.{os.path.splitext(os.path.basename(src))[0]}", [src],
                      depends=headers, extra_compile_args=list(COMPILE_ARGS))
            for src in sources]


class BuildNative(build_ext):
    """build_ext that adds OpenMP when the compiler accepts it (probed once with a tiny file)."""

    def _has_openmp(self) -> bool:
        if os.environ.get("MRTOOL_NO_OPENMP"):
            return False
        tmp = tempfile.mkdtemp(prefix="mrtool-omp-")
        try:
            src = os.path.join(tmp, "probe.c")
            with open(src, "w") as f:
                f.write("#include <omp.h>\nint main(void) { return omp_get_max_threads() > 0 ? 0 : 1; }\n")
            objs = self.compiler.compile([src], output_dir=tmp, extra_postargs=["-fopenmp"])
            self.compiler.link_executable(objs, os.path.join(tmp, "probe"), extra_postargs=["-fopenmp"])
            return True
        except Exception:  # any compiler or linker failure means: no OpenMP
            return False
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def build_extensions(self):
        omp = self._has_openmp()
        for ext in self.extensions:
            if omp:
                ext.extra_compile_args.append("-fopenmp")
                ext.extra_link_args.append("-fopenmp")
                ext.define_macros.append(("MRTOOL_OPENMP", "1"))
        super().build_extensions()


setup(ext_modules=_native_extensions(), cmdclass={"build_ext": BuildNative})
