"""Progress bars on stderr (tqdm), shown only for runs that last over a second."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_factory(unit: str):
    """A factory ``f(total) -> bar`` for :func:`native_model.study.run_study` and friends.

    The bar appears after one second (``delay=1``), so short runs print nothing.
    """
    def make(total: int):
        return tqdm(total=total, unit=unit, file=sys.stderr, delay=1.0, leave=False)
    return make
