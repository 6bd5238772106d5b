"""Packaging and start-up: a built wheel holds the bundled data and the code finds it there;
``survive-py --help`` imports nothing heavy; each subcommand is loaded when it runs, and a missing
one is an error; the one-time kernel-compile notice."""

from __future__ import annotations

import json
import os
import re
import shutil
import site
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from survive_py.cli import COMMANDS, LazyCommand, LazyGroup, main
from survive_py.commands.common import DEFAULT_CAPTURE_COMPANIONS, DEFAULT_CAPTURE_NAME
from survive_py.progress import COMPILE_NOTICE

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "captures" / "scenes"
DEVICE_JSONS = sorted(p.name for p in (REPO / "survive_py" / "simulate" / "devices").glob("*.json"))
HEAVY = ("numpy", "numba", "scipy", "gtsam", "cv2", "matplotlib", "tqdm", "survive_py.pipeline",
         "survive_py.tracking", "decoder", "solver", "calibration")
# pip's words when the build requirements (setuptools, wheel) cannot be fetched: offline, no index
_OFFLINE = ("Could not find a version that satisfies", "No matching distribution found",
            "Failed to establish a new connection", "Temporary failure in name resolution",
            "Network is unreachable", "Max retries exceeded")


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, check=False, capture_output=True, text=True, timeout=300, **kw)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built as ``pip install .`` builds it, from a copy of the tree (the repository is not
    touched: pip builds in the source folder)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    for pkg in ("survive_py", "decoder", "solver", "calibration", "captures"):
        shutil.copytree(REPO / pkg, src / pkg, symlinks=True, ignore=ignore)  # the data links stay links
    out = tmp / "dist"
    r = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(src)])
    if r.returncode != 0:
        text = r.stdout + r.stderr
        if any(s in text for s in _OFFLINE):
            pytest.skip("cannot build a wheel here: pip cannot fetch the build requirements "
                        f"(setuptools, wheel) offline: {text.strip().splitlines()[-1]}")
        pytest.fail(f"pip wheel failed:\n{text}")
    [whl] = out.glob("survive_py-*.whl")
    return whl


def test_wheel_holds_the_default_capture_its_usbdevs_and_the_device_jsons(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for name in (DEFAULT_CAPTURE_NAME, *DEFAULT_CAPTURE_COMPANIONS):
            arc = f"survive_py/data/{name}"
            assert arc in names, f"{arc} is not in the wheel"
            assert z.read(arc) == (SCENES / name).read_bytes(), f"{arc} differs from captures/scenes/{name}"
        assert DEVICE_JSONS, "no device configurations in survive_py/simulate/devices"
        for name in DEVICE_JSONS:
            assert f"survive_py/simulate/devices/{name}" in names, f"device {name} is not in the wheel"


def test_the_installed_code_finds_the_data_through_its_own_lookup(wheel, tmp_path):
    """Unpacked as pip installs it, with no site hooks (so no editable install of the checkout
    can answer): the default capture and every device configuration are found inside it."""
    target = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(target)
    probe = textwrap.dedent("""
        import json, sys
        from pathlib import Path
        import survive_py
        from survive_py.commands.common import default_capture, bundled_file, DEFAULT_CAPTURE_COMPANIONS
        from survive_py.simulate.device_model import DEFAULT_MODEL, load_device
        from survive_py.simulate.scene import DeviceSpec
        cap = default_capture()
        devices = {kind: load_device(DeviceSpec(serial="LHR-TEST0001"), kind).sensor_count for kind in DEFAULT_MODEL}
        print(json.dumps({"package": survive_py.__file__, "capture": str(cap),
                          "companions": [str(bundled_file(n)) for n in DEFAULT_CAPTURE_COMPANIONS],
                          "devices": devices}))
    """)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = os.pathsep.join([str(target), *site.getsitepackages()])
    r = _run([sys.executable, "-S", "-c", probe], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    found = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("package", "capture", "companions"):
        for p in found[key] if isinstance(found[key], list) else [found[key]]:
            assert Path(p).is_relative_to(target), f"{key} {p} is not inside the installed wheel"
    assert Path(found["capture"]).name == DEFAULT_CAPTURE_NAME
    assert all(n > 0 for n in found["devices"].values()), found["devices"]


def test_help_imports_no_subcommand_and_nothing_heavy():
    code = ("import sys\nfrom survive_py.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r} or m in {HEAVY!r} "
            "or m.startswith('survive_py.commands.')))")
    r = _run([sys.executable, "-c", code], cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "Commands:" in r.stdout and all(name in r.stdout for name in COMMANDS)
    assert r.stdout.strip().splitlines()[-1] == "[]", "--help imported " + r.stdout.strip().splitlines()[-1]


def test_every_subcommand_module_is_listed_and_its_short_help_matches():
    modules = {p.stem for p in (REPO / "survive_py" / "commands").glob("*.py")} - {"__init__", "common"}
    assert {c.module for c in COMMANDS.values()} == modules
    ctx = main.make_context("survive-py", ["--help"], resilient_parsing=True)
    for name, spec in COMMANDS.items():
        cmd = main.get_command(ctx, name)
        assert cmd is not None and cmd.name == name
        assert cmd.get_short_help_str(limit=10_000) == spec.short_help, f"cli.COMMANDS[{name!r}] short help"


def test_a_missing_subcommand_module_is_an_error_not_skipped():
    group = LazyGroup(name="survive-py", lazy={"ghost": LazyCommand("ghost_not_written", "ghost", "Haunts.")})
    r = CliRunner().invoke(group, ["--help"])
    assert r.exit_code == 0 and "ghost" in r.output  # listed without importing it
    r = CliRunner().invoke(group, ["ghost"])
    assert r.exit_code == 1
    assert "'ghost' command cannot be loaded" in r.output and "survive_py.commands.ghost_not_written" in r.output
    assert "Traceback" not in r.output


def test_compile_notice_once_on_a_cold_cache_and_never_on_a_warm_one(tmp_path):
    (tmp_path / "kern.py").write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def one(x):
            return x + 1

        @njit(cache=True)
        def two(x):
            return one(x) * 2

        @njit
        def uncached(x):
            return x - 1
    """))
    script = ("import sys\nsys.path.insert(0, sys.argv[1])\n"
              "from survive_py.progress import announce_kernel_compiles\nannounce_kernel_compiles()\n"
              "import kern\nkern.uncached(1)\nprint(kern.two(1) + kern.one(2))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    cold = _run([sys.executable, "-c", script, str(tmp_path)], env=env, cwd=REPO)
    assert cold.returncode == 0, cold.stderr
    assert cold.stdout.strip() == "7" and cold.stderr.count(COMPILE_NOTICE) == 1, cold.stderr
    warm = _run([sys.executable, "-c", script, str(tmp_path)], env=env, cwd=REPO)
    assert warm.returncode == 0, warm.stderr
    assert COMPILE_NOTICE not in warm.stderr, warm.stderr  # the uncached kernel compiled again, silently


_SPY = """
import os, sys
import survive_py.progress as progress
real_exit = os._exit

def spy(code):
    print(f"listening={progress._compile_listener is not None} exit={code}", flush=True)
    real_exit(code)

os._exit = spy
from survive_py.cli import main
main(sys.argv[1:])
"""


@pytest.mark.parametrize("args,listening,status", [
    (["info", "--help"], False, 0),  # help: no kernels run, so no listener
    (["info", str(REPO / "captures" / "default-static.pcap.gz")], True, 0),
    (["info", __file__], True, 2),  # not a capture: one line, exit 2, through the fast exit too
])
def test_the_entry_point_listens_for_compiles_and_leaves_by_the_fast_exit(args, listening, status):
    r = _run([sys.executable, "-c", _SPY, *args], cwd=REPO)
    assert r.returncode == status, r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"listening={listening} exit={status}"
    if args[1] != "--help":
        assert ("events)" in r.stdout) == (status == 0)  # the whole summary was flushed before the exit
        assert ("neither a usbmon pcap" in r.stderr) == (status == 2)


def test_track_leaves_by_the_fast_exit_with_its_files_complete(tmp_path):
    out, st, ev = tmp_path / "poses.csv", tmp_path / "stations.json", tmp_path / "events.jsonl"
    r = _run([sys.executable, "-c", _SPY, "track", "-o", str(out), "--stations", str(st), "--events", str(ev)],
             cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "listening=True exit=0"
    lines = out.read_text().splitlines()
    ok = int(re.search(r"\bok=(\d+)", r.stderr).group(1))
    assert len(lines) >= ok + 1 > 1 and out.read_text().endswith("\n")  # the header and every record, whole
    assert {len(line.split(",")) for line in lines} == {len(lines[0].split(","))}
    assert isinstance(json.loads(st.read_text()), list)


def test_the_test_runner_neither_listens_nor_exits_early():
    from survive_py import progress

    before = progress._compile_listener
    r = CliRunner().invoke(main, ["info", str(REPO / "captures" / "default-static.pcap.gz")])
    assert r.exit_code == 0 and "events)" in r.output
    assert progress._compile_listener is before and not main.fast_exit  # CliRunner output stays clean


def test_simulate_with_a_device_model_it_cannot_read_says_so_in_one_line(tmp_path):
    scene = (REPO / "captures" / "scenes" / "lh2-static.toml").read_text()
    scene = scene.replace('serial = "LHR-5EED0201"', 'serial = "LHR-5EED0201"\nmodel = "no_such_tracker"')
    (tmp_path / "s.toml").write_text(scene)
    r = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.toml"), "-o", str(tmp_path / "x.pcap.gz"),
                                  "--duration", "0.5"])
    assert r.exit_code == 2, r.output
    [line] = r.output.strip().splitlines()
    assert "no_such_tracker" in line and "cannot read" in line
