"""The ``flexlink`` subcommands: one module each, registered by :mod:`crosscheck.cli`."""
