"""Helpers of the reference-bundle tests: write a candidate, run verify, edit a bundle."""

from __future__ import annotations

import json

import numpy as np

from crosscheck.cli import main
from crosscheck.outputs import write_atomic
from reference_bundle.files import DEFAULT_REFERENCE, bundle_files, quantity_entry
from reference_bundle.spec import SPECS


def read_bundle(path=DEFAULT_REFERENCE):
    """(document, arrays) of a bundle's two files."""
    meta = json.loads(path.read_text())
    with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
        return meta, {k: z[k] for k in z.files}


def write_candidate(path, meta, arrays, index=None):
    """Write a candidate bundle (JSON + npz, with a fresh hash) at `path`. Its quantity
    index is `index`, by default exactly `arrays` with entries from `meta` or the specs."""
    npz = path.with_suffix(".npz")
    if index is None:
        index = {k: meta["quantities"].get(k) or quantity_entry(SPECS[k], v)
                 for k, v in arrays.items()}
    meta = dict(meta, arrays_file=npz.name, quantities=index)
    meta.pop("arrays_sha256", None)
    text, data = bundle_files(meta, arrays)
    write_atomic(npz, data)
    write_atomic(path, text)
    return path


def run_verify(candidate, reference, capsys, *options):
    """Run ``flexlink verify``; return (exit code, stdout, stderr)."""
    code = main(["verify", str(candidate), "--reference", str(reference), *options])
    out = capsys.readouterr()
    return code, out.out, out.err


def sums_only(arrays: dict) -> dict:
    """The arrays without the term quantities (what a typical candidate gives)."""
    return {k: v for k, v in arrays.items() if not SPECS[k].part_of}


def diagnosis_lines(out: str) -> list:
    """The ``diagnosis:`` lines of verify's table output."""
    return [line[len("diagnosis: "):] for line in out.splitlines() if line.startswith("diagnosis: ")]


def status_of(out: str) -> dict:
    """Quantity -> status (``ok``, ``FAIL``, ``not provided``) from verify's table."""
    rows = {}
    for line in out.splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 5 and parts[0] in {s.stage for s in SPECS.values()}:
            rows[parts[1]] = "not provided" if "not provided" in line else parts[4]
    return rows
