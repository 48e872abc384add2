"""How much memory a problem will need, estimated before any of it is built.

The dense eigenproblems and propagators grow as the square of the DOF count ``N``; a mesh
of 2000 elements per link (``N`` ~ 18000) needs hundreds of GB. :func:`check_problem_size`
refuses, as bad input, a problem whose estimate exceeds a stated limit
(:data:`DEFAULT_MEMORY_LIMIT_GB` unless the caller passes another).
"""

from __future__ import annotations

from native_model.errors import ProblemTooLarge
from native_model.parameters import LINK_NAMES, Config

#: Memory limit (GB = 1e9 bytes) when the caller states none.
DEFAULT_MEMORY_LIMIT_GB = 8.0
#: Peak memory of the modes of one crank angle per N^2: measured peak resident size of
#: ``flexlink modes`` less its ~150 MB base, 682-718 B N^2 at N = 756 and 1476; 800 for margin.
MODES_BYTES_PER_DOF2 = 800.0
#: Peak memory of the one-cycle propagators per subinterval and N^2 (the exponentials of the
#: 2N x 2N first-order system, open and closed loop, with their work arrays): measured
#: 3.4 GB at N = 126, S = 360, i.e. ~590 B per S N^2; 640 for margin.
PROPAGATOR_BYTES_PER_DOF2 = 640.0
#: Resident size of an idle run (interpreter, NumPy, SciPy, the model code).
BASE_BYTES = 150e6


def dof_upper_bound(cfg: Config, mesh) -> int:
    """An upper bound of the DOF count of mesh spec `mesh` (``"paper"`` or N per link).

    Three DOF per station; a link's stations are its element ends plus its patch ends.
    Computed from the counts alone, so it is cheap for any size.
    """
    stations = 0
    for link in LINK_NAMES:
        elements = cfg.links[link].elements if mesh == "paper" else int(mesh)
        stations += elements + 1 + 2 * len(cfg.patches_on(link))
    return 3 * stations


def estimated_memory_gb(n_dof: int, subintervals: int = 0) -> float:
    """Estimated peak memory (GB) of the modes and, with `subintervals`, the propagators."""
    n2 = float(n_dof) ** 2
    return (BASE_BYTES + MODES_BYTES_PER_DOF2 * n2 + PROPAGATOR_BYTES_PER_DOF2 * subintervals * n2) / 1e9


def check_problem_size(cfg: Config, mesh, subintervals: int = 0,
                       limit_gb: float = DEFAULT_MEMORY_LIMIT_GB) -> float:
    """Raise :class:`ProblemTooLarge` (parameter ``mesh``) if the estimate exceeds `limit_gb`.

    Parameters
    ----------
    cfg : Config
    mesh : {"paper"} or int
        The mesh spec (already parsed).
    subintervals : int, optional
        Subintervals per cycle when propagators are built (0: modes only).
    limit_gb : float, optional
        The limit in GB (1e9 bytes).

    Returns
    -------
    float
        The estimate in GB, when within the limit.
    """
    n_dof = dof_upper_bound(cfg, mesh)
    need = estimated_memory_gb(n_dof, subintervals)
    if need > limit_gb:
        what = f"{n_dof} DOF" + (f" and {subintervals} subintervals" if subintervals else "")
        raise ProblemTooLarge(f"{mesh} ({what}) would need about {need:.3g} GB of memory, more "
                              f"than the limit of {limit_gb:g} GB", need, limit_gb, "mesh")
    return need
