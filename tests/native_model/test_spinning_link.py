"""Running modes of a single link spinning at constant speed: the crank (clamped at O, the
joint mass at A), the other links' elements emptied, through ``assemble`` and ``complex_modes``.

In the link's rotating frame the elastic problem has constant coefficients,
``Mbar delta'' + 2 omega G delta' + (K - omega^2 M_spin) delta = 0`` (gyroscopic term and
centrifugal softening; the element is checked against its Lagrangian elsewhere). The fixed
frame sees ``q = R^T delta`` with ``R' = omega J R`` (J the 90-degree turn of each node's
translation, zero on rotations). A fixed-frame running mode ``(lambda, q)`` frozen at any angle
must therefore be the rotating-frame motion ``delta(t) = exp((lambda + omega J) t) R q``: the
translations of each node seen at ``lambda +- i omega`` (the eigenvalues of J are ``+-i``):

    ``[Mbar (lambda + omega J)^2 + Cbar (lambda + omega J) + Kbar] R q = 0``.

This holds for the exact transport terms of eq. (17) only. Because the link turns uniformly,
the fixed-frame running eigenvalues are also the same at every crank angle.
"""

from dataclasses import replace

import numpy as np

from native_model.assembly import assemble, build_model, rotation
from native_model.element import local_matrices
from native_model.modes import complex_modes

ANGLES = np.radians([0.0, 70.0, 200.0])
ZEROED = ("M", "M_spin", "G", "K", "P_x", "P_y", "P_cf", "P_tan", "d_a", "d_s", "G_a")


def _spinning_crank(paper_cfg, with_constants):
    """Fixed-frame system of the crank alone (its DOF only) and the rotating-frame matrices
    assembled from the element-frame ``local_matrices`` on the same DOF."""
    model = build_model(paper_cfg)
    w = paper_cfg.operation.crank_speed
    crank = [e for e, el in enumerate(model.mesh.elements) if el.link == "crank"]
    zero = lambda c: replace(c, **{k: 0.0 * getattr(c, k) for k in ZEROED})
    only = with_constants(model, [c if e in crank else zero(c) for e, c in enumerate(model.constants)])
    N = model.n_dof
    dofs = sorted({d for e in crank for d in model.mesh.element_dofs[e] if d < N})
    s = assemble(only, ANGLES, w, damping="none")
    ix = np.ix_(range(len(ANGLES)), dofs, dofs)
    sub = replace(s, M=s.M[ix], C=s.C[ix], K=s.K[ix], K_structural=s.K_structural[ix],
                  P=s.P[:, dofs], D_a=s.D_a[:, dofs], D_s=s.D_s[:, :, dofs],
                  dof_names=tuple(model.dof_names[d] for d in dofs))
    rot = {k: np.zeros((N + 1, N + 1)) for k in "MCK"}
    for e in crank:
        Mb, Cb, Kb, _ = local_matrices(model.constants[e], [0.0], [w], [0.0], [0.0], [0.0])
        d = model.mesh.element_dofs[e]
        for k, X in zip("MCK", (Mb, Cb, Kb)):
            rot[k][np.ix_(d, d)] += X[0]
    rot = {k: X[np.ix_(dofs, dofs)] for k, X in rot.items()}
    # node-wise rotation into the crank axes and the generator J (R' = omega J R)
    n = len(dofs)
    J = np.zeros((n, n))
    R = np.zeros((len(ANGLES), n, n))
    R6 = rotation(ANGLES)
    J6 = rotation(np.zeros(1), 1)[0]
    for i in range(0, n, 3):  # the crank's DOF come in (X, Y, phi) triples per node
        R[:, i:i + 3, i:i + 3] = R6[:, :3, :3]
        J[i:i + 3, i:i + 3] = J6[:3, :3]
    return sub, rot, R, J, w


def test_fixed_frame_running_modes_are_the_rotating_problem_seen_turning(paper_cfg, with_constants):
    """The residual of the rotating-frame equation for every fixed-frame mode, relative to
    ``(|lambda|^2 |M| + |lambda| |C| + |K|) |q|``: measured 4e-16; tolerance 1e-12 (the
    eigenvectors are backward stable to ~1e-13 of that scale). With the transport terms'
    signs flipped the residual is O(1e-3) (test below)."""
    assert _rotating_residual(paper_cfg, with_constants) <= 1e-12


def _rotating_residual(paper_cfg, with_constants):
    sub, rot, R, J, w = _spinning_crank(paper_cfg, with_constants)
    cm = complex_modes(sub, track=False)
    n = sub.M.shape[1]
    worst = 0.0
    for i in range(len(ANGLES)):
        for r in range(2 * n):
            lam, q = cm.lam[i, r], cm.X[i, n:, r]
            S = lam * np.eye(n) + w * J
            res = (rot["M"] @ S @ S + rot["C"] @ S + rot["K"]) @ (R[i] @ q)
            scale = (abs(lam) ** 2 * np.linalg.norm(rot["M"], 2) + abs(lam) * np.linalg.norm(rot["C"], 2)
                     + np.linalg.norm(rot["K"], 2)) * np.linalg.norm(q)
            worst = max(worst, np.linalg.norm(res) / scale)
    return worst


def test_running_eigenvalues_are_the_same_at_every_angle(paper_cfg, with_constants):
    """Uniform rotation: the fixed-frame running eigenvalues do not depend on the crank angle
    (undamped: purely imaginary up to round-off; measured 1.2e-13 relative; tolerance 1e-10,
    the accuracy of the eigenvalues)."""
    sub, _, _, _, _ = _spinning_crank(paper_cfg, with_constants)
    lam = complex_modes(sub, track=False).lam
    f = np.sort(lam.imag, axis=1)
    np.testing.assert_allclose(f[1:], np.broadcast_to(f[0], f[1:].shape), rtol=1e-10)
    assert np.max(np.abs(lam.real)) <= 1e-12 * np.max(np.abs(lam))


def test_spinning_check_fails_with_a_flipped_gyroscopic_transport(paper_cfg, with_constants, monkeypatch):
    """The check can fail: the transport terms ``R^T A R'`` (first derivative of R) with the
    wrong sign in the production structure."""
    import native_model.lincomb as lincomb

    real = lincomb.RotatedBlock.coefficients

    def flipped(self, out, scalar, theta, a=0, b=0, **kw):
        return real(self, out, -scalar if b == 1 else scalar, theta, a, b, **kw)

    monkeypatch.setattr(lincomb.RotatedBlock, "coefficients", flipped)
    assert _rotating_residual(paper_cfg, with_constants) > 1e-6
