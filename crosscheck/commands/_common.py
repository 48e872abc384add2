"""Helpers shared by the subcommands: common options and argument types.

Writing outputs (JSON, atomic files, output folders) is :mod:`crosscheck.outputs`.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from native_model.mesh import parse_mesh_spec
from native_model.parameters import Config, load_config
from native_model.problem_size import DEFAULT_MEMORY_LIMIT_GB, check_problem_size


def add_config_option(parser) -> None:
    """``--config FILE`` (default: the embedded paper example)."""
    parser.add_argument(
        "--config", metavar="FILE", default=None,
        help="parameter file (TOML); default: the paper's four-bar (native_model/data/paper_fourbar.toml)",
    )


def finite_float(text: str) -> float:
    """argparse type: a finite number (``nan`` and ``inf`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def add_mesh_option(parser) -> None:
    """``--mesh`` and the ``--memory-limit`` that caps the problem size it asks for."""
    parser.add_argument("--mesh", default="paper",
                        help="'paper' or N elements per link (default paper)")
    parser.add_argument("--memory-limit", type=positive_float, default=DEFAULT_MEMORY_LIMIT_GB,
                        metavar="GB", help="refuse a problem estimated to need more memory "
                        f"(default {DEFAULT_MEMORY_LIMIT_GB:g} GB)")


def checked_mesh(args, cfg: Config, subintervals: int = 0):
    """The parsed ``--mesh``, refused (exit 2) if its estimated memory exceeds the limit."""
    mesh = parse_mesh_spec(args.mesh)
    check_problem_size(cfg, mesh, subintervals, args.memory_limit)
    return mesh


def config_of(args) -> Config:
    """The validated configuration named by ``--config``."""
    return load_config(args.config)


def angles_rad(values_deg) -> np.ndarray:
    """Crank angles in degrees (finite: the parser's :func:`finite_float`), as radians."""
    return np.radians(np.asarray(values_deg, dtype=float))
