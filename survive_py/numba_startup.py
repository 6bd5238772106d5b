"""numba's start-up for the command line, without importing SciPy.

The first numba kernel a process loads (from the on-disk cache or by compiling it) sets up numba's
CPU target, which imports ``numba.np.arraymath``.  That module imports ``scipy.linalg`` once, only
to learn whether a BLAS is there (its ``_HAVE_BLAS``), and uses the answer in one place: whether
``np.correlate`` and ``np.convolve`` of float vectors, when they are compiled, call BLAS's inner
product or a loop of its own.  Importing ``scipy.linalg`` costs 0.16-0.2 s here (SciPy's array-API
layer touches every lazy submodule of numpy), a sixteenth of a 60 s replay, and no kernel of this
project calls ``np.correlate``, ``np.convolve`` or anything else of BLAS.

:func:`skip_blas_probe` lets that one probe answer "no BLAS" without the import; every other use
of BLAS in numba (``np.dot``, ``@``, ``np.linalg`` in a kernel) still imports SciPy when it is
compiled and works as before.  The command line calls it for the commands that run kernels (its
own process only: a program that imports the library keeps numba's own start-up).
"""

from __future__ import annotations

import sys


def skip_blas_probe() -> bool:
    """Set up numba's ``np.correlate`` / ``np.convolve`` choice without importing SciPy (module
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
