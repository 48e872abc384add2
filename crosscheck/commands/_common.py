"""Helpers shared by the subcommands: common options, JSON output, atomic writes."""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from native_model.errors import InputError
from native_model.parameters import Config, load_config


def add_config_option(parser) -> None:
    """``--config FILE`` (default: the embedded paper example)."""
    parser.add_argument(
        "--config", metavar="FILE", default=None,
        help="parameter file (TOML); default: the paper's four-bar (native_model/data/paper_fourbar.toml)",
    )


def config_of(args) -> Config:
    """The validated configuration named by ``--config``."""
    return load_config(args.config)


def to_jsonable(obj):
    """Convert numpy arrays and scalars (recursively) to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def print_json(obj) -> None:
    """Print `obj` as indented JSON on stdout."""
    json.dump(to_jsonable(obj), sys.stdout, indent=2)
    sys.stdout.write("\n")


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write a file under a temporary name in the same folder, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def angles_rad(values_deg) -> np.ndarray:
    """Crank angles given in degrees on the command line, as radians (finite only)."""
    a = np.asarray(values_deg, dtype=float)
    if not np.all(np.isfinite(a)):
        raise InputError("--angles: every angle must be a finite number of degrees")
    return np.radians(a)
