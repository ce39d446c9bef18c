"""The one place that compiles Python loops to machine code (numba).

Why: tracking works on ten small windows per stereo pair. Written as numpy or OpenCV calls,
each step costs its call overhead (a few microseconds) rather than its few thousand pixels,
and a pair needs hundreds of such calls. The same steps as plain loops, compiled, cost their
data. Every kernel is compiled without fast-math (results must not depend on reordering) and
cached on disk, so only the first run of a version pays the compilation (a few seconds);
later processes load it in a fraction of a second.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable

import numba
from llvmlite import ir  # numba's own code generator
from numba.core import types
from numba.extending import intrinsic

from handrecon.core.fileio import source_hash

_PACKAGE = Path(__file__).resolve().parent.parent  # the handrecon package


def _cache_dir() -> str | None:
    """A cache folder for this exact source of the package. numba checks a cached kernel
    against its own file only, not against the kernels it calls in other modules: keyed
    by every module's source, an edit anywhere compiles afresh rather than running stale
    code. The package's own folder where it can be written (a venv), else the user's cache,
    else a temporary folder."""
    name = f"numba-{source_hash(sorted(_PACKAGE.rglob('*.py')))}"
    for base in (_PACKAGE / "__pycache__", Path.home() / ".cache" / "handrecon", Path(tempfile.gettempdir())):
        d = base / name
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d, os.W_OK):
            _prune(base, keep=d)
            return str(d)
    return None


def _prune(base: Path, keep: Path) -> None:
    """Drop the caches of earlier sources (1-2 MB each) not used for a day: another
    process of another version may still be using a recent one."""
    day_ago = time.time() - 86400
    for old in base.glob("numba-*"):
        try:
            if old != keep and old.stat().st_mtime < day_ago:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


def compiled_before(*modules: str) -> bool:
    """Whether kernels of each of these modules (names in the package) of this source are
    in the cache already (else their first use compiles them: several seconds)."""
    d = numba.config.CACHE_DIR
    return bool(d) and all(any(Path(d).rglob(f"{m}.*.nbi")) for m in modules)


if not numba.config.CACHE_DIR:  # a folder the user chose stands
    numba.config.CACHE_DIR = _cache_dir() or ""


def kernel(fn: Callable | None = None, *, inline: bool = False) -> Callable:
    """Compile ``fn`` (nopython, cached, releases the GIL: trackers may run side by side).
    ``@kernel(inline=True)``: a small helper other kernels inline where they call it (its
    arithmetic then vectorises with the caller's loop)."""
    def compile_(f: Callable) -> Callable:
        return numba.njit(cache=bool(numba.config.CACHE_DIR), nogil=True, fastmath=False,
                          error_model="numpy", inline="always" if inline else "never")(f)
    return compile_ if fn is None else compile_(fn)


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma), for kernels only: the step of the matrix
    products an FMA-using BLAS (OpenBLAS on this machine) makes under numpy's ``@``, so
    that :func:`handrecon.stereo.reproject.triangulate_rows` gives numpy's bits there."""
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)
    return types.float64(types.float64, types.float64, types.float64), codegen
