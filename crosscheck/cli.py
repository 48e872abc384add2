"""The ``flexlink`` command line: argparse subcommands, thin wrappers over library functions.

Each module in :mod:`crosscheck.commands` defines ``add_parser(subparsers)`` (which sets
``func`` on its parser) and ``run(args) -> int``. Bad input (an
:class:`~native_model.errors.InputError`) is printed as one line on stderr and exits 2;
a numerical failure (:class:`~native_model.errors.NumericalError`) exits 3.
"""

from __future__ import annotations

import os

# The dense matrices here are small (tens to hundreds of rows): BLAS threads only contend
# for the two cores (measured 2x slower precompute with threads on). Before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import pkgutil  # noqa: E402
import sys  # noqa: E402

from native_model.errors import InputError, NumericalError  # noqa: E402

import crosscheck.commands as _commands  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand of :mod:`crosscheck.commands`."""
    parser = argparse.ArgumentParser(
        prog="flexlink",
        description="Flexible four-bar linkage with piezo control: KED model, Exudyn cross-check.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{_commands.__name__}.{info.name}")
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexlink`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"flexlink {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except NumericalError as exc:
        print(f"flexlink {args.command}: numerical failure: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # stdout piped into a reader that stopped early (e.g. `head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
