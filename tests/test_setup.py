"""The set-up works on every Python the project promises, and says why in one line elsewhere.

The promised versions are the ``Programming Language :: Python :: 3.x`` classifiers of
``pyproject.toml`` (the README names the same range). Interpreters are looked up on PATH and
in pyenv; an absent one is skipped. Resolving the pins asks the package registry for
metadata only (``pip install --dry-run``), about half a minute per interpreter.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
PROMISED = [c.rsplit(":: ", 1)[1] for c in PYPROJECT["project"]["classifiers"]
            if re.fullmatch(r"Programming Language :: Python :: 3\.\d+", c)]


def _interpreter(version: str) -> str | None:
    """A working ``python{version}``: pyenv's shims exist for versions that are not active."""
    candidates = [str(p) for p in sorted(Path.home().glob(f".pyenv/versions/{version}.*/bin/"
                                                          f"python{version}"))]
    candidates.append(shutil.which(f"python{version}") or "")
    for c in filter(None, candidates):
        if subprocess.run([c, "-c", "pass"], capture_output=True).returncode == 0:
            return c
    return None


def test_the_promised_range_is_the_one_declared():
    low = PYPROJECT["project"]["requires-python"]
    assert low == f">={PROMISED[0]}", (low, PROMISED)
    assert f"Python {PROMISED[0]}-{PROMISED[-1]}" in (REPO / "README.md").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("version", PROMISED)
def test_pinned_environment_resolves(version, tmp_path):
    py = _interpreter(version)
    if py is None:
        pytest.skip(f"no Python {version} on this machine")
    report = tmp_path / "report.json"
    proc = subprocess.run(
        [py, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet",
         "--report", str(report), "-r", str(REPO / "environment.txt")],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    chosen = {i["metadata"]["name"].lower(): i["metadata"]["version"]
              for i in json.loads(report.read_text())["install"]}
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==([^\s;]+)\s*(?:$|;\s*sys_platform == \"linux\")",
                           (REPO / "environment.txt").read_text(), re.M))
    for name, pinned in pins.items():
        got = chosen.get(name.lower().replace("_", "-"), "")
        assert got.split("+")[0] == pinned, (name, pinned, got)  # 2.13.0+cpu is 2.13.0


@pytest.mark.parametrize("python", ["3.10", "missing"])
def test_setup_stops_in_one_line_on_an_unusable_python(python, tmp_path):
    py = str(tmp_path / "no-such-python") if python == "missing" else _interpreter(python)
    if py is None:
        pytest.skip(f"no Python {python} on this machine")
    proc = subprocess.run(["bash", str(REPO / "scripts" / "setup.sh")],
                          env={"PATH": "/usr/bin:/bin", "PYTHON": py}, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Python >= 3.11" in lines[0], proc.stderr
    assert py in lines[0]
