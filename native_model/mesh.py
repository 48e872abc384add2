"""Finite-element mesh of the linkage: nodes, elements, global DOF numbering.

Nodes of a link are numbered ``n0 .. nE`` from the link's first node (O, A, C). Global
DOF per node are elastic displacements ``(X, Y, phi)`` in the fixed frame. Joints A and B
share their translations (named ``A.X, A.Y, B.X, B.Y``); each link keeps its own
rotation there. The crank is clamped at O (held by the motor); the follower is pinned
at C (its rotation ``follower.n0.phi`` is free). DOF order: links crank, coupler,
follower; nodes in order; X, Y, phi; a joint's translations at their first occurrence.
The paper's mesh (2 + 4 + 4 elements) has exactly 30 DOF.

Mesh options: ``"paper"`` (equal elements, counts from the parameter file; patches are
integrated over partial element spans) or an integer ``N`` (N equal elements per link
with nodes added at every patch end).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from native_model.errors import InputError
from native_model.parameters import LINK_NAMES, Config

#: Two stations closer than this (m) are one node: far below any patch or element size.
NODE_MERGE_TOL = 1e-9

#: Which node of which link is a joint, by (link, first|last) -> joint name.
JOINT_OF = {("crank", "last"): "A", ("coupler", "first"): "A",
            ("coupler", "last"): "B", ("follower", "last"): "B"}


@dataclass(frozen=True)
class Element:
    """One beam element: its link, index, end stations (m from the link's first node)."""

    link: str
    index: int
    s0: float
    s1: float

    @property
    def length(self) -> float:
        """Element length in metres."""
        return self.s1 - self.s0


@dataclass(frozen=True)
class Mesh:
    """Nodes, elements and DOF numbering of the linkage.

    Attributes
    ----------
    stations : dict
        Link name -> array of node stations (m from the link's first node).
    elements : tuple of Element
    element_dofs : ndarray of int, shape (n_elements, 6)
        Global DOF index of each element DOF (u1, v1, phi1, u2, v2, phi2 mapped to
        X1, Y1, phi1, X2, Y2, phi2); constrained DOF point at index ``n_dof`` (a ground
        slot that the assembly drops).
    dof_names : tuple of str
    """

    spec: str
    stations: dict
    elements: tuple
    element_dofs: np.ndarray
    dof_names: tuple
    node_dofs: dict = field(repr=False)

    @property
    def n_dof(self) -> int:
        """Number of free elastic DOF."""
        return len(self.dof_names)

    def dof(self, name: str) -> int:
        """Index of a named DOF."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise InputError(f"no DOF named {name!r} in this mesh") from None

    def element_at(self, link: str, s: float) -> tuple[Element, float]:
        """The element of `link` containing station `s`, and the local coordinate there."""
        for el in self.elements:
            if el.link == link and el.s0 - NODE_MERGE_TOL <= s <= el.s1 + NODE_MERGE_TOL:
                return el, s - el.s0
        raise InputError(f"station {s} m is not on the {link}")


def link_stations(cfg: Config, link: str, spec: str | int) -> np.ndarray:
    """Node stations of one link for a mesh spec (``"paper"`` or N per link)."""
    L = cfg.links[link].length
    if spec == "paper":
        return np.linspace(0.0, L, cfg.links[link].elements + 1)
    n = int(spec)
    base = np.linspace(0.0, L, n + 1)
    ends = [x for p in cfg.patches_on(link) for x in (p.start, p.end)]
    s = np.sort(np.concatenate([base, ends]))
    keep = np.concatenate([[True], np.diff(s) > NODE_MERGE_TOL])
    s = s[keep]
    s[-1] = L
    return s


def parse_mesh_spec(spec) -> str | int:
    """``"paper"`` or a positive integer number of elements per link."""
    if spec in (None, "paper"):
        return "paper"
    try:
        n = int(spec)
    except (TypeError, ValueError):
        raise InputError(f"expected 'paper' or a positive integer, got {spec!r}", "mesh") from None
    if n < 1:
        raise InputError(f"expected a positive number of elements per link, got {n}", "mesh")
    return n


def build_mesh(cfg: Config, spec="paper", supports: bool = True) -> Mesh:
    """Build the mesh of the linkage for ``spec`` = ``"paper"`` or N elements per link.

    ``supports=False`` leaves O and C free (no clamp, no pin): for checks that need the
    rigid-body translations in the DOF space (e.g. total mass).
    """
    spec = parse_mesh_spec(spec)
    stations = {link: link_stations(cfg, link, spec) for link in LINK_NAMES}
    return mesh_from_stations(stations, str(spec), supports)


def bisected_stations(cfg: Config, link: str, levels: int) -> np.ndarray:
    """Link ends and patch ends, every interval bisected `levels` times: a nested family
    of meshes with a constant refinement ratio 2 (for convergence-rate studies)."""
    s = np.unique(np.round([0.0, cfg.links[link].length,
                            *[x for p in cfg.patches_on(link) for x in (p.start, p.end)]], 12))
    for _ in range(levels):
        s = np.sort(np.concatenate([s, 0.5 * (s[:-1] + s[1:])]))
    return s


def mesh_from_stations(stations: dict, spec: str = "custom", supports: bool = True) -> Mesh:
    """Mesh with the given node stations per link (metres from the link's first node)."""
    names: list[str] = []
    node_dofs: dict[tuple[str, int], tuple[int, int, int]] = {}
    joint_translation: dict[str, tuple[int, int]] = {}
    ground = -1  # replaced by n_dof below

    def new(name: str) -> int:
        names.append(name)
        return len(names) - 1

    for link in LINK_NAMES:
        s = stations[link]
        last = len(s) - 1
        for k in range(len(s)):
            pos = "first" if k == 0 else "last" if k == last else None
            joint = JOINT_OF.get((link, pos))
            if supports and link == "crank" and k == 0:
                node_dofs[(link, k)] = (ground, ground, ground)  # clamped at O
                continue
            if supports and link == "follower" and k == 0:
                node_dofs[(link, k)] = (ground, ground, new(f"{link}.n{k}.phi"))  # pinned at C
                continue
            if joint is not None:
                if joint not in joint_translation:
                    joint_translation[joint] = (new(f"{joint}.X"), new(f"{joint}.Y"))
                x, y = joint_translation[joint]
            else:
                x, y = new(f"{link}.n{k}.X"), new(f"{link}.n{k}.Y")
            node_dofs[(link, k)] = (x, y, new(f"{link}.n{k}.phi"))

    n = len(names)
    elements, edofs = [], []
    for link in LINK_NAMES:
        s = stations[link]
        for k in range(len(s) - 1):
            elements.append(Element(link, k, float(s[k]), float(s[k + 1])))
            edofs.append(node_dofs[(link, k)] + node_dofs[(link, k + 1)])
    element_dofs = np.array(edofs, dtype=int)
    element_dofs[element_dofs == ground] = n
    node_dofs = {key: tuple(n if d == ground else d for d in v) for key, v in node_dofs.items()}
    return Mesh(str(spec), stations, tuple(elements), element_dofs, tuple(names), node_dofs)


def common_dofs(fine: Mesh, coarse: Mesh) -> np.ndarray:
    """Indices into ``fine.dof_names`` of the DOF of `coarse`, matched by node station.

    Every node of `coarse` must be a node of `fine` (true for the paper mesh inside any
    ``N``-mesh with N a multiple of the paper's element counts). Used to compare mode
    shapes and responses of different meshes (and solvers) on their common nodes.
    """
    out = []
    for name in coarse.dof_names:
        parts = name.split(".")
        if len(parts) == 2:  # joint translation A.X, B.Y: the same name in every mesh
            out.append(fine.dof(name))
            continue
        link, node, comp = parts
        s = coarse.stations[link][int(node[1:])]
        k = np.flatnonzero(np.abs(fine.stations[link] - s) < NODE_MERGE_TOL)
        if k.size != 1:
            raise InputError(f"node {link}.{node} of the {coarse.spec} mesh is not a node of the {fine.spec} mesh")
        out.append(fine.dof(f"{link}.n{k[0]}.{comp}"))
    return np.array(out, dtype=int)
