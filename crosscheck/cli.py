"""The ``flexlink`` command line: argparse subcommands, thin wrappers over library functions.

Each module in :mod:`crosscheck.commands` defines ``add_parser(subparsers)`` (which sets
``func`` on its parser) and ``run(args) -> int``. Bad input (an
:class:`~native_model.errors.InputError`, a usage error, an output location that cannot be
written) is printed as one line on stderr and exits 2; a numerical failure
(:class:`~native_model.errors.NumericalError`) exits 3; Ctrl-C exits 130 with one line,
also when a library turned the interrupt into an error of its own (see
:mod:`native_model.interrupt`), and nothing is renamed into place after it.
"""

from __future__ import annotations

import os

# The dense matrices here are small (tens to hundreds of rows): BLAS threads only contend
# for the two cores (measured 2x slower precompute with threads on). Before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import errno  # noqa: E402
import importlib  # noqa: E402
import pkgutil  # noqa: E402
import sys  # noqa: E402

import crosscheck.commands as _commands  # noqa: E402
from native_model import interrupt  # noqa: E402
from native_model.errors import InputError, NumericalError, ProblemTooLarge  # noqa: E402


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (and exit 2, as argparse's do)."""

    def error(self, message):
        """Print ``PROG: error: MESSAGE`` on one line and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _flags(parser: argparse.ArgumentParser) -> dict:
    """Destination name -> long option string of each optional argument of `parser`."""
    return {a.dest: max(a.option_strings, key=len) for a in parser._actions if a.option_strings}


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand of :mod:`crosscheck.commands`."""
    parser = _Parser(
        prog="flexlink",
        description="Flexible four-bar linkage with piezo control: KED model, Exudyn cross-check.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{_commands.__name__}.{info.name}")
        module.add_parser(sub)
    for command in sub.choices.values():
        command.set_defaults(_flags=_flags(command))
    return parser


def input_error_message(exc: InputError, flags: dict) -> str:
    """The one-line message of `exc`, naming the command-line flag that set the bad value."""
    flag = flags.get(exc.parameter)
    if flag is None:
        return str(exc)
    text = f"{flag}: {exc.reason}"
    if isinstance(exc, ProblemTooLarge) and "memory_limit" in flags:
        text += f" (raise it with {flags['memory_limit']} GB)"
    return text


class _ClosedStream:
    """Stands for a standard output that was closed before the run: writing is an error."""

    def write(self, text):
        raise OSError(errno.EBADF, "standard output is closed")

    def flush(self):
        pass


def _quiet_stdout() -> None:
    """Point stdout at the null device (nothing more to write, no error at exit)."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, AttributeError, ValueError):
        pass
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexlink`` console script."""
    interrupt.install()  # first: importing the commands' libraries takes a while
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        return _interrupted("flexlink")
    if sys.stdout is None:
        sys.stdout = _ClosedStream()
    where = f"flexlink {args.command}"
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        interrupt.check()  # an interrupt that a library swallowed still stops the run
        return code
    except KeyboardInterrupt:
        return _interrupted(where)
    except InputError as exc:
        if interrupt.requested():
            return _interrupted(where)
        print(f"{where}: error: {input_error_message(exc, args._flags)}", file=sys.stderr)
        return 2
    except NumericalError as exc:
        if interrupt.requested():
            return _interrupted(where)
        print(f"{where}: numerical failure: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # stdout piped into a reader that stopped early (e.g. `head`)
        _quiet_stdout()
        return 1
    except OSError as exc:
        if interrupt.requested():
            return _interrupted(where)
        if exc.errno not in (errno.EBADF, errno.ENOSPC, errno.EIO):
            raise
        _quiet_stdout()
        print(f"{where}: error: cannot write the output: {exc.strerror}", file=sys.stderr)
        return 2
    except Exception:
        if interrupt.requested():
            return _interrupted(where)
        raise


def _interrupted(where: str) -> int:
    print(f"{where}: interrupted", file=sys.stderr)
    return 130


def run() -> None:
    """The console script: :func:`main`, then exit with its code.

    After an interrupt the process ends at once (``os._exit``), without the interpreter's
    finalisation: the outputs were already removed while the interrupt unwound, and a worker
    thread still inside a solver (the dense eigensolver's thread pool) can make finalisation
    abort (SIGABRT, "PyThreadState_Get ... finalizing") or end by SIGINT instead of 130 —
    both seen, rarely, under load.
    """
    code = main()
    if code == 130:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    run()
