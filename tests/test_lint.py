"""Static checks as tests, so that the README's test command (what ``.ci/run`` runs) covers them:
``ruff check`` and ``mypy`` on the modules listed under ``[tool.mypy] files`` in pyproject.toml
(the rules are configured there too).  Each is skipped, with the reason, when its tool is not
installed."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def checked_paths() -> list[str]:
    """The modules held to the static checks (``[tool.mypy] files``)."""
    conf = tomllib.loads((REPO / "pyproject.toml").read_text())
    files: list[str] = conf["tool"]["mypy"]["files"]
    return files


def test_the_checked_modules_exist():
    missing = [f for f in checked_paths() if not (REPO / f).is_file()]
    assert not missing, f"listed under [tool.mypy] files but absent: {missing}"
    assert len(checked_paths()) >= 20


def _tool(name: str) -> list[str]:
    """The command that runs ``name`` (its module under this interpreter, else the executable)."""
    probe = subprocess.run([sys.executable, "-m", name, "--version"], capture_output=True, cwd=REPO)
    if probe.returncode == 0:
        return [sys.executable, "-m", name]
    exe = shutil.which(name)
    if exe is None:
        pytest.skip(f"{name} is not installed (pip install {name})")
    return [exe]


def test_ruff_is_clean_on_the_checked_modules():
    r = subprocess.run([*_tool("ruff"), "check", "--no-cache", *checked_paths()], capture_output=True, text=True,
                       cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_is_clean_on_the_checked_modules():
    r = subprocess.run([*_tool("mypy"), "--no-incremental"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
