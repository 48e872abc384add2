"""Ctrl-C, remembered: a run that was interrupted stops and writes nothing into place.

A library that catches exceptions around a solver (Exudyn turns an exception raised in a
Python callback into its own error) can hide a KeyboardInterrupt. The command line installs
:func:`install`, so an interrupt is also recorded here; :func:`check` raises
KeyboardInterrupt once one was requested (the output writers call it before renaming
anything into place, and long loops may call it to stop early).
"""

from __future__ import annotations

import signal

_requested = False


def _on_sigint(signum, frame):
    global _requested
    _requested = True
    raise KeyboardInterrupt


def install() -> None:
    """Record every SIGINT (and raise KeyboardInterrupt as Python does by default)."""
    global _requested
    _requested = False
    signal.signal(signal.SIGINT, _on_sigint)


def requested() -> bool:
    """True once a SIGINT arrived after :func:`install`."""
    return _requested


def check() -> None:
    """Raise KeyboardInterrupt if an interrupt was requested."""
    if _requested:
        raise KeyboardInterrupt
