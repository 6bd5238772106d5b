"""survive_py.numba_startup: numba set up without SciPy gives the same decode, and numba's BLAS still works."""

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("numba")


def _run(code: str) -> str:
    """``code`` in a fresh interpreter (a process whose numba target is not set up yet); its stdout."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


DECODE = """
    import sys, hashlib
    import numpy as np
    {setup}
    from survive_py.commands.common import default_capture
    from survive_py.pipeline import open_capture
    h = hashlib.sha256()
    n = 0
    for cols, objs in open_capture(default_capture()).batches():
        for c in cols:
            for k in sorted(c.cols):
                a = c.cols[k]
                h.update(repr(a.tolist()).encode() if a.dtype == object else np.ascontiguousarray(a).tobytes())
            n += len(c)
    import numba.np.arraymath as am
    print(n, h.hexdigest(), am._HAVE_BLAS, "scipy.linalg" in sys.modules)
"""


def test_decode_without_scipy_is_the_same():
    plain = _run(DECODE.format(setup=""))
    skipped = _run(DECODE.format(setup="from survive_py.numba_startup import skip_blas_probe; "
                                       "assert skip_blas_probe()"))
    n, digest, have_blas, scipy_loaded = plain.split()
    n2, digest2, have_blas2, scipy_loaded2 = skipped.split()
    assert int(n) > 1000 and (n2, digest2) == (n, digest)  # every decoded column the same, byte for byte
    assert (have_blas, scipy_loaded) == ("True", "True")  # numba's own start-up imports scipy.linalg ...
    assert (have_blas2, scipy_loaded2) == ("False", "False")  # ... the skipped probe does not


def test_blas_still_works_after_the_skipped_probe():
    out = _run("""
        import numpy as np
        from survive_py.numba_startup import skip_blas_probe
        assert skip_blas_probe()
        assert not skip_blas_probe()  # (once: numba's target is set up now)
        import numba.np.linalg as L
        assert L.ensure_blas.__name__ == "ensure_blas"  # numba's own probe is back
        from numba import njit

        @njit
        def mm(a, b):
            return a @ b

        a = np.arange(6.0).reshape(2, 3)
        b = np.arange(12.0).reshape(3, 4)
        print(np.array_equal(mm(a, b), a @ b))
    """)
    assert out == "True"
