"""Error types of flexlink.

`InputError` is bad input (a configuration value, a command-line value, a malformed
file): the command line prints its one-line message and exits with status 2. A library
function that rejects one of its own arguments names it in ``parameter`` (e.g.
``"subintervals"``) and says what is wrong with the value; the command line shows the flag
that set it (``--subintervals``). `NumericalError` is a numerical failure detected at run
time (a singular matrix, a non-finite value, an unstable loop): it is reported, never
silently carried on.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input; the message names what is wrong in one line.

    Parameters
    ----------
    reason : str
        What is wrong, in one line.
    parameter : str, optional
        Name of the library argument that holds the bad value; the message is then
        ``"<parameter>: <reason>"``.
    """

    def __init__(self, reason: str, parameter: str | None = None):
        super().__init__(f"{parameter}: {reason}" if parameter else reason)
        self.reason = reason
        self.parameter = parameter


class ProblemTooLarge(InputError):
    """The problem asked for would need more memory than the stated limit.

    Parameters
    ----------
    reason : str
        What was asked and how much memory it needs.
    needed_gb, limit_gb : float
        Estimated peak memory and the limit, in GB (1e9 bytes).
    parameter : str, optional
        The argument that sets the size (e.g. ``"mesh"``).
    """

    def __init__(self, reason: str, needed_gb: float, limit_gb: float, parameter: str | None = None):
        super().__init__(reason, parameter)
        self.needed_gb = needed_gb
        self.limit_gb = limit_gb


class NumericalError(RuntimeError):
    """A numerical failure (singular matrix, NaN, unstable loop, saturation misuse)."""
