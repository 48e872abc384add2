"""Timing of the runtime element API (not a test; run ``python -m native_model.symbolic.bench``).

Times :func:`native_model.element.element_constants` for a mesh of 10 loaded elements and
:func:`native_model.element.local_matrices` for those 10 elements over 360 crank positions
(the paper's default subinterval count), reporting the median of several repetitions.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from native_model.element import element_constants, element_constants_many, local_matrices
from native_model.symbolic.sample import random_element

#: Mesh size of the paper's linkage (2 + 4 + 4 elements) and subintervals per cycle.
N_ELEMENTS, N_STATES = 10, 360


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(repeats: int = 21, seed: int = 0) -> dict:
    """Median wall times (s) of the element API on a 10-element mesh.

    Parameters
    ----------
    repeats : int
        Repetitions per measurement; the median is reported.
    seed : int
        Seed of the random (loaded: beam, actuator, sensor, end masses) elements.

    Returns
    -------
    dict
        ``element_constants_10`` (all 10 elements, one call each), ``element_constants_many_10``
        (all 10 in one batched call), ``local_matrices_10x360`` (all 10
        elements, one batched call each over 360 states).
    """
    rng = np.random.default_rng(seed)
    elements = [random_element(rng).runtime_args() for _ in range(N_ELEMENTS)]
    consts = [element_constants(*args) for args in elements]
    states = [rng.uniform(-1, 1, N_STATES) for _ in range(5)]
    return {
        "element_constants_10": _median_time(lambda: [element_constants(*a) for a in elements], repeats),
        "element_constants_many_10": _median_time(lambda: element_constants_many(elements), repeats),
        "local_matrices_10x360": _median_time(lambda: [local_matrices(c, *states) for c in consts], repeats),
    }


def main() -> None:
    """Print :func:`bench` results in milliseconds."""
    for name, seconds in bench().items():
        print(f"{name}: {seconds * 1e3:.3f} ms (median)")


if __name__ == "__main__":
    main()
