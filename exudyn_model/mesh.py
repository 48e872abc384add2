"""Node stations, element sections and native DOF names of the Exudyn beam model.

Everything here is re-derived from the parameter file and the conventions of DESIGN.md; the
native FE mesh code is deliberately not imported (the cross-check compares the two).

Conventions
-----------
Each link has its own nodes, numbered from its first node (O for the crank, A for the coupler,
C for the follower). A *station* is a node's distance (m) from that first node along the
undeformed link. The Exudyn mesh of a link is the union of

* the mesh stations: ``k * L / E`` for ``k = 0..E`` (``E`` = the paper's element count for
  ``mesh="paper"``, the caller's integer otherwise), and
* the two end stations of every patch on the link,

so that every element lies either wholly under a patch (composite section) or wholly on the
bare link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.errors import InputError
from native_model.parameters import LINK_NAMES, Config, Patch, beam_section, patch_section

#: Two stations closer than this fraction of the link length are the same node. The patch
#: stations of the data file are given to 0.01 mm, far coarser than this.
STATION_MERGE_FRACTION = 1e-9


@dataclass(frozen=True)
class LinkMesh:
    """Stations and element sections of one link.

    Attributes
    ----------
    link : str
        Link name (``crank``, ``coupler`` or ``follower``).
    length : float
        Undeformed link length, m.
    stations : numpy.ndarray
        Node stations (m from the link's first node), increasing, first 0 and last ``length``.
    sections : tuple of Section
        Section of every element (``len(stations) - 1``): bare link, or bare link plus the
        layer pair of the patch that covers it.
    patch_nodes : dict
        Maps the index of a patch in ``cfg.patches`` to the (first, second) local node indices
        of its end stations.
    """

    link: str
    length: float
    stations: np.ndarray
    sections: tuple
    patch_nodes: dict

    @property
    def n_elements(self) -> int:
        """Number of elements of the link."""
        return len(self.stations) - 1


def elements_per_link(cfg: Config, mesh) -> dict[str, int]:
    """Mesh element counts per link: the paper's (``mesh="paper"``) or ``mesh`` on every link.

    Raises
    ------
    InputError
        If `mesh` is neither ``"paper"`` nor a positive integer.
    """
    if isinstance(mesh, str):
        if mesh != "paper":
            raise InputError(f"mesh: must be 'paper' or a positive integer (got {mesh!r})")
        return {name: cfg.links[name].elements for name in LINK_NAMES}
    if isinstance(mesh, bool) or not isinstance(mesh, (int, np.integer)) or mesh < 1:
        raise InputError(f"mesh: must be 'paper' or a positive integer (got {mesh!r})")
    return {name: int(mesh) for name in LINK_NAMES}


def _merge(stations: np.ndarray, tol: float) -> np.ndarray:
    s = np.sort(stations)
    keep = np.concatenate([[True], np.diff(s) > tol])
    return s[keep]


def link_mesh(cfg: Config, link: str, n_elements: int) -> LinkMesh:
    """Mesh of one link: `n_elements` equal elements plus nodes at every patch end.

    Parameters
    ----------
    cfg : Config
        The parameter set.
    link : str
        Link name.
    n_elements : int
        Number of equal elements before the patch ends are inserted.

    Returns
    -------
    LinkMesh
    """
    L = cfg.links[link].length
    tol = STATION_MERGE_FRACTION * L
    on_link = [(i, p) for i, p in enumerate(cfg.patches) if p.link == link]
    raw = [np.linspace(0.0, L, n_elements + 1)]
    raw += [np.array([p.start, p.end]) for _, p in on_link]
    stations = _merge(np.concatenate(raw), tol)
    stations[0], stations[-1] = 0.0, L
    base = beam_section(cfg, link)
    sections = []
    for a, b in zip(stations[:-1], stations[1:]):
        mid = 0.5 * (a + b)
        cover = [p for _, p in on_link if p.start - tol <= mid <= p.end + tol]
        sec = base
        for p in cover:
            sec = sec + patch_section(cfg, p)
        sections.append(sec)
    patch_nodes = {}
    for i, p in on_link:
        first = int(np.argmin(np.abs(stations - p.start)))
        second = int(np.argmin(np.abs(stations - p.end)))
        patch_nodes[i] = (first, second)
    return LinkMesh(link, L, stations, tuple(sections), patch_nodes)


def paper_stations(cfg: Config, link: str) -> np.ndarray:
    """Stations of the native (paper) mesh nodes ``n0..nE`` of a link, m."""
    lk = cfg.links[link]
    return np.linspace(0.0, lk.length, lk.elements + 1)


def native_dof_names(cfg: Config) -> list[str]:
    """Names of the native KED model's elastic DOF, in its global order.

    Links crank, coupler, follower; on each link its paper-mesh nodes ``n0..nE`` in order;
    per node ``X``, ``Y`` (global elastic translations), then ``phi`` (the link's own elastic
    rotation). The translations of the joints are named ``A.X, A.Y`` (crank end = coupler
    start) and ``B.X, B.Y`` (coupler end = follower end) and listed at their first
    occurrence only. Clamped or pinned DOF (``crank.n0.X/Y/phi``, ``follower.n0.X/Y``) are
    left out. The paper mesh (2 / 4 / 4 elements) gives 30 names.

    Parameters
    ----------
    cfg : Config
        The parameter set (its ``links.<name>.elements`` define the paper mesh).

    Returns
    -------
    list of str
    """
    names: list[str] = []
    for link, kind, k, _s in native_nodes(cfg):
        label = _translation_label(cfg, link, k)
        if kind in ("free", "joint_first") and label is not None:
            names += [f"{label}.X", f"{label}.Y"]
        if not (link == "crank" and k == 0):
            names.append(f"{link}.n{k}.phi")
    return names


def _translation_label(cfg: Config, link: str, k: int) -> str | None:
    """Name prefix of the translation of node `k` of `link` (None if clamped/pinned)."""
    E = cfg.links[link].elements
    if link == "crank":
        return None if k == 0 else ("A" if k == E else f"crank.n{k}")
    if link == "coupler":
        return "A" if k == 0 else ("B" if k == E else f"coupler.n{k}")
    return None if k == 0 else ("B" if k == E else f"follower.n{k}")


def native_nodes(cfg: Config):
    """Paper-mesh nodes as ``(link, kind, k, station)``.

    ``kind`` is ``"fixed"`` (crank O, follower C: no translation DOF), ``"joint_first"``
    (first occurrence of A or B: translations listed here), ``"joint_again"`` (A on the
    coupler, B on the follower: translations already listed) or ``"free"``.
    """
    out = []
    for link in LINK_NAMES:
        E = cfg.links[link].elements
        for k, s in enumerate(paper_stations(cfg, link)):
            if (link == "crank" and k == 0) or (link == "follower" and k == 0):
                kind = "fixed"
            elif (link == "crank" and k == E) or (link == "coupler" and k == E):
                kind = "joint_first"
            elif (link == "coupler" and k == 0) or (link == "follower" and k == E):
                kind = "joint_again"
            else:
                kind = "free"
            out.append((link, kind, k, float(s)))
    return out


def patch_index(cfg: Config, patch: Patch) -> int:
    """Index of `patch` in ``cfg.patches``."""
    for i, p in enumerate(cfg.patches):
        if p is patch or p == patch:
            return i
    raise InputError("patch is not one of cfg.patches")


