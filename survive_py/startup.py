"""What the command line does to start fast: numba without SciPy, and the garbage collector held
through the start-up.  Both only in a command-line process (a program that imports the library
keeps Python's and numba's own behaviour).

**numba without SciPy** (:func:`skip_blas_probe`).  The first numba kernel a process loads (from
the on-disk cache or by compiling it) sets up numba's CPU target, which imports
``numba.np.arraymath``.  That module imports ``scipy.linalg`` once, only to learn whether a BLAS is
there (its ``_HAVE_BLAS``), and uses the answer in one place: whether ``np.correlate`` and
``np.convolve`` of float vectors, when they are compiled, call BLAS's inner product or a loop of its
own.  Importing ``scipy.linalg`` costs 0.16-0.2 s here (SciPy's array-API layer touches every lazy
submodule of numpy), a sixteenth of a 60 s replay, and no kernel of this project calls
``np.correlate``, ``np.convolve`` or anything else of BLAS.  The probe is let answer "no BLAS"
without the import; every other use of BLAS in numba (``np.dot``, ``@``, ``np.linalg`` in a kernel)
still imports SciPy when it is compiled and works as before.

**The garbage collector** (:func:`hold_gc`, :func:`settle_gc`, :func:`gc_held`).  Python's cyclic
collector runs after every 700 new container objects, and every so often over the whole heap.  The
imports (numba, GTSAM, numpy: some 150 000 objects) and the survey pass make that costly: a full
collection takes 20-60 ms, and a 60 s replay spent 0.14 s of its first process and 0.07 s of its
second in them.  Yet neither makes cyclic garbage that grows with the capture: a process's first
survey leaves some 900 objects (numba's kernel loading: llvmlite IR types, closures), a later one
160-210 of the pipeline's own on a 9.5 s and on a 60 s capture alike, and no arrays
(``tests/test_cli_startup.py``).
So the collector is held while they run, and then everything they left is frozen
(``gc.freeze``: kept out of every later collection, and shared, not copied, by a forked second
process) before the collector runs again for the tracking, which makes and frees its own objects.
"""

from __future__ import annotations

import contextlib
import gc
import sys
from collections.abc import Iterator


def skip_blas_probe() -> bool:
    """Set up numba's ``np.correlate`` / ``np.convolve`` choice without importing SciPy (the module
    docstring).  True when it was done here; False when there was nothing to save (numba's target
    is set up already, SciPy's linalg is loaded already) or numba is not the expected shape."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False
    try:
        import numba.np.linalg as nb_linalg
    except ImportError:
        return False
    probe = getattr(nb_linalg, "ensure_blas", None)
    if probe is None:
        return False

    def _no_blas_probe() -> None:
        raise ImportError("survive-py: numba's BLAS probe skipped (no kernel of it uses BLAS)")

    nb_linalg.ensure_blas = _no_blas_probe
    try:
        import numba.np.arraymath  # noqa: F401  (runs the probe, now without SciPy)
    finally:
        nb_linalg.ensure_blas = probe
    return True


_held = False  # the collector was enabled, and is held by hold_gc
_cli = False  # hold_gc was called: a command-line process, whose collector this module may hold


def hold_gc() -> None:
    """Hold Python's garbage collector (the module docstring) until :func:`settle_gc`, and mark this
    process as one whose collector :func:`gc_held` may hold (the command line's: it calls this at
    its start); nothing more when the collector is held or disabled already."""
    global _held, _cli
    _cli = True
    if gc.isenabled():
        gc.disable()
        _held = True


def settle_gc() -> None:
    """Freeze every object made so far out of later collections and let the collector run again,
    when :func:`hold_gc` held it (else nothing)."""
    global _held
    if _held:
        _held = False
        gc.freeze()
        gc.enable()


@contextlib.contextmanager
def gc_held() -> Iterator[None]:
    """In a command-line process (:func:`hold_gc` was called), the collector held for the ``with``
    block, then :func:`settle_gc` (also when it raises); elsewhere nothing (a program or a test
    session that calls a command keeps its collector as it is: frozen objects are never collected)."""
    if _cli:
        hold_gc()
    try:
        yield
    finally:
        settle_gc()
