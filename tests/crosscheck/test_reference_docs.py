"""The "first candidate in 30 minutes" walk-through of docs/reference_bundle.md works as
written: its commands and its script, run in order in an empty folder, give the output the
page shows, with exit status 0."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "reference_bundle.md"


def walkthrough() -> str:
    text = DOC.read_text()
    start = text.index("## First candidate in 30 minutes")
    return text[start:text.index("\n## ", start + 1)]


def blocks(section: str, lang: str) -> list:
    """The code blocks of one language, dedented, in order."""
    return [textwrap.dedent(b) for b in re.findall(rf"```{lang}\n(.*?)```", section, re.S)]


def run_command(line: str, cwd: Path):
    assert line.startswith("flexlink "), line
    return subprocess.run([sys.executable, "-m", "crosscheck.cli", *line.split()[1:]], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_first_candidate_walkthrough_runs_as_written(tmp_path):
    section = walkthrough()
    (export,), (verify,) = (b.strip().splitlines() for b in blocks(section, "sh"))
    (script,) = blocks(section, "python")
    (shown,) = blocks(section, "text")
    assert run_command(export, tmp_path).returncode == 0
    (tmp_path / "first_candidate.py").write_text(script)
    r = subprocess.run([sys.executable, "first_candidate.py"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    r = run_command(verify, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.rstrip().endswith(shown.rstrip()), r.stdout
    assert "FAIL" not in r.stdout
