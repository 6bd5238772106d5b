"""survive_py.startup: numba set up without SciPy gives the same decode and numba's BLAS still works; the
garbage collector is held only in a command-line process, and the survey it is held for leaves no
garbage that grows with the capture."""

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
    skipped = _run(DECODE.format(setup="from survive_py.startup import skip_blas_probe; "
                                       "assert skip_blas_probe()"))
    n, digest, have_blas, scipy_loaded = plain.split()
    n2, digest2, have_blas2, scipy_loaded2 = skipped.split()
    assert int(n) > 1000 and (n2, digest2) == (n, digest)  # every decoded column the same, byte for byte
    assert (have_blas, scipy_loaded) == ("True", "True")  # numba's own start-up imports scipy.linalg ...
    assert (have_blas2, scipy_loaded2) == ("False", "False")  # ... the skipped probe does not


def test_blas_still_works_after_the_skipped_probe():
    out = _run("""
        import numpy as np
        from survive_py.startup import skip_blas_probe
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


def test_gc_is_held_only_in_a_command_line_process():
    out = _run("""
        import gc
        from survive_py.startup import gc_held, hold_gc, settle_gc
        with gc_held():  # (not a command-line process yet: nothing)
            assert gc.isenabled()
        hold_gc()  # (what the command line does at its start)
        assert not gc.isenabled()
        settle_gc()
        assert gc.isenabled() and gc.get_freeze_count() > 1000  # the objects so far are frozen
        try:
            with gc_held():
                assert not gc.isenabled()
                raise KeyError
        except KeyError:
            pass
        print(gc.isenabled())
    """)
    assert out == "True"


def test_the_survey_leaves_no_garbage_that_grows_with_the_capture():
    """The cyclic garbage of one survey, after a first one has loaded the kernels: bounded (a few
    hundred objects of the pipeline's own), no more on a 20 s capture than on a 9.5 s one."""
    out = _run("""
        import gc
        from pathlib import Path
        from survive_py.commands.common import default_capture
        from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions
        short = str(default_capture())  # 9.5 s, one stop
        long = str(Path(short).parent / "lh2-robot.pcap.gz")  # 20 s, moves and stops
        for path in (short, short, long):
            gc.collect()
            gc.disable()
            pipe = TrackerPipeline(TrackOptions(), path, None)
            pipe.survey(path, None)
            del pipe
            print(gc.collect())
            gc.enable()
    """)
    first, short, long = (int(n) for n in out.split())
    assert short < 400 and long < short + 100, (first, short, long)
