"""``decoder.router``: a batch's columns come out in an order that does not depend on the string
hash's per-process seed (a set's order did: which device's columns came first, and with it which
device's still run set up the station geometry, changed from one run to the next on WM1-wand)."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import REPO, shared_capture

_ORDER = """
import sys
from survive_py.pipeline import open_capture
cap = open_capture(sys.argv[1], light=False)
for i, (cols, objs) in enumerate(cap.batches()):
    print(",".join(f"{c.device}:{c.kind}" for c in cols))
    if i == 5:
        break
"""


def test_the_column_order_of_a_multi_device_capture_is_the_same_for_every_hash_seed():
    path = shared_capture("WM1-wand.pcap.gz")  # three devices: HMD, T20 and the RF wand
    outs = []
    for seed in ("0", "7", "11"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        r = subprocess.run([sys.executable, "-c", _ORDER, str(path)], capture_output=True, text=True, env=env,
                           cwd=REPO, timeout=300)
        assert r.returncode == 0, r.stderr
        outs.append(r.stdout)
    devices = {cell.split(":")[0] for line in outs[0].splitlines() for cell in line.split(",") if cell}
    assert len(devices) >= 2, devices  # (an order to keep)
    assert outs[0] == outs[1] == outs[2], outs
