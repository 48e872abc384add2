"""Error types of flexlink.

`InputError` is bad input (a configuration value, a command-line value, a malformed
file): the command line prints its one-line message and exits with status 2.
`NumericalError` is a numerical failure detected at run time (a singular matrix, a
non-finite value, an unstable loop): it is reported, never silently carried on.
"""


class InputError(ValueError):
    """Bad input; the message names what is wrong in one line."""


class NumericalError(RuntimeError):
    """A numerical failure (singular matrix, NaN, unstable loop, saturation misuse)."""
