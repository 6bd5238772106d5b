"""Start-up time against the project's targets: ``survive-py --help`` <= 0.3 s and ``survive-py info``
on a small capture <= 1.0 s, whole process, warm.

    python3 bench/startup.py [--repeat N] [--capture PATH] [--keep-env]

Each command is a subprocess timed whole (interpreter start, imports, work, exit), stdout discarded:
one untimed warm-up run (numba's kernel cache, the page cache, the bytecode cache), then the median
of ``--repeat`` runs (5).  The child's own CPU time (user + system, ``os.wait4``) is shown beside the
wall time: on a shared machine the wall time carries the other processes' load, the CPU time less so.
``python -c pass`` is the floor every command pays.

"Warm" includes Python's bytecode cache: the children run without ``PYTHONDONTWRITEBYTECODE`` (a pip
install compiles the bytecode; a checkout writes it on the first run), so that the warm-up leaves the
``.pyc`` files a user's second run finds.  ``--keep-env`` runs them in this environment as it is.

Not a test: speed lives here.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SMALL_CAPTURE = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
HELP_S, INFO_S = 0.3, 1.0


def survive_py_cmd() -> list[str]:
    """The installed entry point (beside this interpreter, not the pyenv shim), else ``-m``."""
    exe = Path(sys.executable).with_name("survive-py")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("survive-py")
    return [found] if found else [sys.executable, "-m", "survive_py.cli"]


@dataclass
class Timing:
    walls: list[float]
    cpus: list[float]
    rc: int
    err: str

    @property
    def wall(self) -> float:
        return statistics.median(self.walls)

    @property
    def cpu(self) -> float:
        return statistics.median(self.cpus)


def run_once(cmd: list[str], env: dict[str, str]) -> tuple[float, float, int, str]:
    """Wall seconds, the child's CPU seconds, exit status, last stderr line."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = p.stderr.read() if p.stderr else b""
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    lines = err.decode(errors="replace").strip().splitlines()
    return wall, ru.ru_utime + ru.ru_stime, p.returncode, lines[-1] if lines else ""


def measure(cmd: list[str], env: dict[str, str], repeat: int) -> Timing:
    run_once(cmd, env)  # warm-up, untimed
    walls, cpus, rc, err = [], [], 0, ""
    for _ in range(repeat):
        wall, cpu, code, last = run_once(cmd, env)
        walls.append(wall)
        cpus.append(cpu)
        if code != 0:
            rc, err = code, last
    return Timing(walls, cpus, rc, err)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per command (median; default 5)")
    ap.add_argument("--capture", type=Path, default=SMALL_CAPTURE, help="the small capture for info")
    ap.add_argument("--keep-env", action="store_true", help="keep PYTHONDONTWRITEBYTECODE if it is set")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    if not args.capture.is_file():
        ap.error(f"no capture {args.capture}")

    env = dict(os.environ)
    if not args.keep_env:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    exe = survive_py_cmd()
    size_kb = args.capture.stat().st_size / 1024
    try:
        cap_label = str(args.capture.relative_to(REPO))
    except ValueError:
        cap_label = str(args.capture)
    rows = [  # label, command, target (None: reference only)
        ("python -c pass", [sys.executable, "-c", "pass"], None),
        ("survive-py --help", [*exe, "--help"], HELP_S),
        (f"survive-py info {cap_label} ({size_kb:.0f} KB)", [*exe, "info", str(args.capture)], INFO_S),
    ]
    print(f"bench/startup.py: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start, "
          f"python {sys.version.split()[0]}, entry point {' '.join(exe)}; bytecode cache "
          f"{'as the environment says' if args.keep_env else 'on'}; warm-up, then median of {args.repeat}")
    width = max(len(r[0]) for r in rows)
    hdr = f"{'command':{width}} | wall s (median)  min    max  | cpu s | target | verdict"
    print(hdr)
    print("-" * len(hdr))
    failed = False
    verdicts = []
    for label, cmd, target in rows:
        t = measure(cmd, env, args.repeat)
        if t.rc != 0:
            verdict = f"ERROR (exit {t.rc}: {t.err})"
            failed = True
        elif target is None:
            verdict = "reference"
        else:
            verdict = "PASS" if t.wall <= target else "FAIL"
        tgt = f"<= {target:.1f}" if target is not None else "-"
        print(f"{label:{width}} | {t.wall:10.3f}    {min(t.walls):6.3f} {max(t.walls):6.3f} | {t.cpu:5.2f} | "
              f"{tgt:>6} | {verdict}")
        if target is not None:
            verdicts.append((label, t.wall, target, verdict))
    print(f"\nverdicts (load average {os.getloadavg()[0]:.2f} at the end; other processes on these CPUs "
          "lengthen the wall times):")
    for label, wall, target, verdict in verdicts:
        print(f"  {label}: {wall:.3f} s, target <= {target:.1f} s -> {verdict}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
