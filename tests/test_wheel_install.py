"""The wheel, installed into a fresh virtual environment outside the repository, runs.

Builds the project's wheel from a copy of the source tree, installs it (and its
dependencies, from the package sources pip is configured with; its cache may serve them)
into a new venv in a temporary folder, and runs the commands a user starts with from a
folder outside the repository: nothing may read the source tree (package data only).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Not part of the source distribution (environments, caches, outputs).
SKIP = shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__", "results", "mutants",
                              ".pytest_cache")


def _run(cmd, cwd, env, timeout=900):
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stderr[-3000:]}"
    return r


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_the_main_commands(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=SKIP)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", tmp_path / "dist", src],
         tmp_path, env)
    (wheel,) = (tmp_path / "dist").glob("flexlink-*.whl")
    venv.create(tmp_path / "venv", with_pip=True)
    bin_ = tmp_path / "venv" / "bin"
    _run([bin_ / "python", "-m", "pip", "install", "--quiet", wheel], tmp_path, env)
    run = tmp_path / "run"
    run.mkdir()
    where = _run([bin_ / "python", "-c", "import native_model, reference_bundle; "
                  "print(native_model.__file__); print(reference_bundle.__file__)"], run, env).stdout
    assert str(REPO) not in where and str(tmp_path / "venv") in where

    flexlink = bin_ / "flexlink"
    _run([flexlink, "export-reference", "--out", "bundle.json"], run, env)
    report = json.loads(_run([flexlink, "verify", "bundle.json", "--json"], run, env).stdout)
    assert report["agree"] and "site-packages" in report["reference"]  # default: package data
    doc = json.loads(_run([flexlink, "simulate", "--cycles", "1", "--out", "sim", "--json"], run, env).stdout)
    assert doc["solver"] == "native" and (run / "sim" / "results.json").is_file()
    _run([flexlink, "crosscheck", "--quick", "--out", "cc"], run, env, timeout=1200)
    assert (run / "cc" / "report.md").is_file()
