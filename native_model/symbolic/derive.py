"""The energy-derived oracle of the beam-piezo element (section 2.1 of the paper).

The element equation (13), ``Mbar ddelta + Cbar ddelta + Kbar delta = Pbar - d_a^T v_a``,
and the sensor output (15), ``v_s = d_s delta``, are obtained here *without* the
Appendix A formulas: the kinetic energy T (eqs. 6-7) and potential energy W (eqs. 9-10,
errata applied) are built symbolically and Lagrange's equation (11) is applied by CasADi
differentiation. This is the judge of the appendix form (:mod:`.appendix`) and of the
generated code.

Conventions
-----------
* Local frame ``(o, x, y)``: origin ``(X0, Y0)`` at the first node, ``x`` along the
  undeformed neutral line, rotated by ``theta`` from the global ``X`` axis.
* A point ``(x, y)`` moves to eq. (7) ``X = X0 + (x+u)c - (y+v)s``,
  ``Y = Y0 + (y+v)c + (x+u)s`` with eq. (2) ``u = U - y V'``, ``v = V``.
* Cross-section integrals by moments: a *segment* gives ``rhoA = int rho dA``,
  ``rhoI = int rho y^2 dA`` (and ``EA``, ``EI`` likewise); first moments vanish because
  the beam is symmetric and each patch is a symmetric pair of layers. Integrands are
  quadratic in ``y``, so ``int f dA = m0 f(0) + m2 (f(1) + f(-1) - 2 f(0))/2`` is exact.
* Piezo layer pair: upper layer ``y in [y1, y2]``, lower layer ``y in [-y2, -y1]``,
  width ``b = A/(2 (y2 - y1))`` with ``A`` the area of both layers, thickness ``h``.
  Poling ``"reverse"``: the applied field ``v/h`` acts with sign +1 in the upper and -1 in
  the lower layer (bending); ``"same"``: +1 in both (axial).
* Sensor output sign convention: the pair's layers are read in parallel with their
  poling signs (capacitance ``2 C_s``, ``C_s = xi' b L_s / h_s``), so a reverse-poled
  pair outputs the upper layer's bending voltage (axial parts cancel) and a same-poled
  pair the common axial voltage. Positive output = tension in the upper layer for the
  reverse pair. The paper's printed reverse-pair ``d_s`` has the opposite sign (ERRATA).
* Actuator term of W with the erratum of eq. (9): ``(e31/h) dv eps_x``.
"""

from __future__ import annotations

import casadi as ca

from native_model.symbolic.basis import integrate, shape_functions

#: Rows of the segment parameter matrix (one column per segment).
SEGMENT_FIELDS = ("x1", "x2", "rhoA", "rhoI", "EA", "EI")
#: End-mass parameters.
MASS_FIELDS = ("m_L", "m_R", "I_L", "I_R")
#: Actuator coupling parameters (``xi33T`` enters ``G_a``).
ACTUATOR_FIELDS = ("x1", "x2", "e31", "A", "h", "y1", "y2", "xi33T")
#: Sensor coupling parameters (``L_s`` is the whole patch length, for ``C_s``).
SENSOR_FIELDS = ("x1", "x2", "L_s", "e31", "A", "h", "y1", "y2", "xi33T", "d31", "E")
#: Rigid-motion inputs of the oracle.
MOTION_FIELDS = ("theta", "dtheta", "ddtheta", "dX0", "dY0", "ddX0", "ddY0")
POLINGS = ("reverse", "same")


def _moments(f, ys, m0, m2):
    """``int f dA`` for ``f`` quadratic in ``y`` with ``int dA = m0``, ``int y dA = 0``,
    ``int y^2 dA = m2``."""
    f0 = ca.substitute(f, ys, 0)
    fp = ca.substitute(f, ys, 1)
    fm = ca.substitute(f, ys, -1)
    return m0 * f0 + m2 * (0.5 * (fp + fm) - f0)


def _layer_pair(f, ys, y1, y2, area, poling):
    """``sum_layers p_layer int_layer f dA`` over a symmetric pair (``f`` cubic in ``y`` at most).

    The upper layer has sign +1, the lower one +1 (``"same"``) or -1 (``"reverse"``).
    """
    _check_poling(poling)
    b = area / (2 * (y2 - y1))
    upper = b * integrate(lambda y: ca.substitute(f, ys, y), y1, y2, degree=3)
    lower = b * integrate(lambda y: ca.substitute(f, ys, y), -y2, -y1, degree=3)
    return upper - lower if poling == "reverse" else upper + lower


def _check_poling(poling):
    if poling not in POLINGS:
        raise ValueError(f"poling must be one of {POLINGS}, got {poling!r}")


def _energies(n_segments, actuator_poling, sensor_poling, actuator_term, strain="linear"):
    """Symbols and the symbolic T, W and sensor voltage of one element (see :func:`element_oracle`).

    ``strain="nonlinear"`` adds the von Karman term ``1/2 V'^2`` to the strain of eq. (3).
    """
    _check_poling(actuator_poling)
    _check_poling(sensor_poling)
    if actuator_term not in ("corrected", "printed"):
        raise ValueError(f"actuator_term must be 'corrected' or 'printed', got {actuator_term!r}")
    sym = ca.SX.sym
    L = sym("L")
    seg = sym("seg", len(SEGMENT_FIELDS), n_segments)
    masses = sym("masses", len(MASS_FIELDS))
    act = sym("act", len(ACTUATOR_FIELDS))
    sen = sym("sen", len(SENSOR_FIELDS))
    motion = {name: sym(name) for name in MOTION_FIELDS}
    th, dth = motion["theta"], motion["dtheta"]
    q, qd, qdd = sym("delta", 6), sym("ddelta", 6), sym("dddelta", 6)
    X0, Y0 = sym("X0"), sym("Y0")
    va = sym("v_a")
    xs, ys = sym("x"), sym("y")

    # eqs. (1), (2), (7): position of the material point (x, y) and its velocity
    Nu, Nv = shape_functions(xs, L)
    U, V = Nu @ q, Nv @ q
    dV = ca.jacobian(V, xs)
    u, v = U - ys * dV, V
    c, s = ca.cos(th), ca.sin(th)
    X = X0 + (xs + u) * c - (ys + v) * s
    Y = Y0 + (ys + v) * c + (xs + u) * s
    config, config_rate = ca.vertcat(q, X0, Y0, th), ca.vertcat(qd, motion["dX0"], motion["dY0"], dth)
    Xd = ca.jtimes(X, config, config_rate)
    Yd = ca.jtimes(Y, config, config_rate)
    half_speed2 = 0.5 * (Xd**2 + Yd**2)

    # eq. (3): strain (plus the von Karman term for the geometric stiffness)
    eps = ca.jacobian(U, xs) - ys * ca.jacobian(dV, xs)
    if strain == "nonlinear":
        eps = eps + 0.5 * dV**2
    elif strain != "linear":
        raise ValueError(f"strain must be 'linear' or 'nonlinear', got {strain!r}")

    T = 0
    W = 0
    for k in range(n_segments):
        x1, x2, rhoA, rhoI, EA, EI = (seg[i, k] for i in range(len(SEGMENT_FIELDS)))
        t_line = _moments(half_speed2, ys, rhoA, rhoI)
        w_line = _moments(0.5 * eps**2, ys, EA, EI)
        T += integrate(lambda x: ca.substitute(t_line, xs, x), x1, x2)
        W += integrate(lambda x: ca.substitute(w_line, xs, x), x1, x2, degree=8)

    # concentrated masses at the nodes: translation of the node, rotation theta + phi_end
    m_L, m_R, I_L, I_R = (masses[i] for i in range(4))
    for m, I, xe, iphi in ((m_L, I_L, 0, 2), (m_R, I_R, L, 5)):
        speed2 = ca.substitute(ca.substitute(2 * half_speed2, ys, 0), xs, xe)
        T += 0.5 * m * speed2 + 0.5 * I * (dth + qd[iphi]) ** 2

    # actuator, eq. (9) with the erratum: int [ p (e31/h) v eps - 1/2 xi/h^2 v^2 ] dV
    a = dict(zip(ACTUATOR_FIELDS, (act[i] for i in range(len(ACTUATOR_FIELDS)))))
    coupling = a["e31"] / a["h"] * va * eps
    if actuator_term == "printed":
        # printed: 1/2 int (eps sigma + (e31/h) v - ...) dV, sigma = E eps + p e31 v / h
        coupling = 0.5 * coupling + 0.5 * a["e31"] / a["h"] * va
    line = _layer_pair(coupling, ys, a["y1"], a["y2"], a["A"], actuator_poling)
    W += integrate(lambda x: ca.substitute(line, xs, x), a["x1"], a["x2"])
    W -= 0.5 * a["xi33T"] / a["h"] ** 2 * va**2 * a["A"] * (a["x2"] - a["x1"])

    # sensor: stiffening e31^2/xi' on the layer pair (eq. 4c), output (15)
    z = dict(zip(SENSOR_FIELDS, (sen[i] for i in range(len(SENSOR_FIELDS)))))
    xi_s = z["xi33T"] - z["d31"] ** 2 * z["E"]
    stiff = 0.5 * z["e31"] ** 2 / xi_s * eps**2
    line = _layer_pair(stiff, ys, z["y1"], z["y2"], z["A"], "same")
    W += integrate(lambda x: ca.substitute(line, xs, x), z["x1"], z["x2"], degree=8)
    b_s = z["A"] / (2 * (z["y2"] - z["y1"]))
    charge_line = _layer_pair(z["e31"] / z["h"] * eps, ys, z["y1"], z["y2"], z["A"], sensor_poling)
    charge = integrate(lambda x: ca.substitute(charge_line, xs, x), z["x1"], z["x2"])
    capacitance = 2 * xi_s * b_s * z["L_s"] / z["h"]
    v_s = charge / capacitance

    return {
        "L": L, "seg": seg, "masses": masses, "act": act, "sen": sen, "motion": motion,
        "q": q, "qd": qd, "qdd": qdd, "X0": X0, "Y0": Y0, "va": va, "T": T, "W": W, "v_s": v_s,
    }


def element_oracle(
    n_segments: int = 1,
    actuator_poling: str = "reverse",
    sensor_poling: str = "reverse",
    actuator_term: str = "corrected",
) -> ca.Function:
    """CasADi Function of the element equation (13) and sensor output (15) from T and W.

    Parameters
    ----------
    n_segments : int
        Number of uniform segments (the beam and each layer pair are segments).
    actuator_poling, sensor_poling : {"reverse", "same"}
        Poling of the one actuator and the one sensor pair.
    actuator_term : {"corrected", "printed"}
        ``"corrected"``: the actuator term of eq. (9) is ``(e31/h) dv eps_x`` (ERRATA);
        ``"printed"``: ``(e31/h) dv`` as printed (kept only for the erratum test).

    Returns
    -------
    casadi.Function
        Inputs ``L``, ``seg`` (6 x n_segments, rows :data:`SEGMENT_FIELDS`), ``masses``
        (:data:`MASS_FIELDS`), ``act`` (:data:`ACTUATOR_FIELDS`), ``sen``
        (:data:`SENSOR_FIELDS`) and the rigid motion :data:`MOTION_FIELDS`. Outputs
        ``M, C, K`` (6x6), ``P`` (6x1), ``d_a`` (1x6), ``G_a`` (1x1), ``d_s`` (1x6).

    Notes
    -----
    Lagrange's equation is applied as ``R = d/dt(dT/d ddelta) - dT/d delta + dW/d delta``,
    the time derivative taken with ``jtimes`` over the state
    ``(delta, ddelta, X0, Y0, theta, dX0, dY0, dtheta)`` with rates
    ``(ddelta, dddelta, dX0, dY0, dtheta, ddX0, ddY0, ddtheta)``. Then ``M = dR/d dddelta``,
    ``C = dR/d ddelta``, ``K = dR/d delta``, ``P = -R(delta = ddelta = dddelta = 0, v = 0)``,
    ``d_a^T = dR/dv``, ``G_a = -d^2 W/dv^2``, ``d_s = d v_s/d delta``.
    """
    e = _energies(n_segments, actuator_poling, sensor_poling, actuator_term)
    q, qd, qdd, va, T, W, v_s = (e[k] for k in ("q", "qd", "qdd", "va", "T", "W", "v_s"))
    motion, X0, Y0 = e["motion"], e["X0"], e["Y0"]
    th, dth, ddth = motion["theta"], motion["dtheta"], motion["ddtheta"]
    # Lagrange's equation (11)
    state = ca.vertcat(q, qd, X0, Y0, th, motion["dX0"], motion["dY0"], dth)
    rate = ca.vertcat(qd, qdd, motion["dX0"], motion["dY0"], dth, motion["ddX0"], motion["ddY0"], ddth)
    p = ca.gradient(T, qd)
    R = ca.jtimes(p, state, rate) - ca.gradient(T, q) + ca.gradient(W, q)
    P = -ca.substitute(R, ca.vertcat(q, qd, qdd, va), ca.DM.zeros(19))
    outputs = {
        "M": ca.jacobian(R, qdd),
        "C": ca.jacobian(R, qd),
        "K": ca.jacobian(R, q),
        "P": P,
        "d_a": ca.jacobian(R, va).T,
        "G_a": -ca.hessian(W, va)[0],
        "d_s": ca.jacobian(v_s, q),
    }
    # everything left is linear in (delta, ddelta, dddelta, v): evaluate at zero
    flat = ca.vertcat(q, qd, qdd, va)
    for key in ("M", "C", "K", "d_a", "G_a", "d_s"):
        outputs[key] = ca.substitute(outputs[key], flat, ca.DM.zeros(19))
    names_in = ["L", "seg", "masses", "act", "sen", *MOTION_FIELDS]
    args_in = [e["L"], e["seg"], e["masses"], e["act"], e["sen"], *(motion[n] for n in MOTION_FIELDS)]
    return ca.Function(
        "element_oracle", args_in, [ca.densify(v) for v in outputs.values()],
        names_in, list(outputs),
    )


def energy_function(
    n_segments: int = 1,
    actuator_poling: str = "reverse",
    sensor_poling: str = "reverse",
) -> ca.Function:
    """The element's kinetic and potential energy and sensor voltage as a CasADi Function.

    Parameters
    ----------
    n_segments : int
        Number of uniform segments.
    actuator_poling, sensor_poling : {"reverse", "same"}
        Poling of the one actuator and the one sensor pair.

    Returns
    -------
    casadi.Function
        Inputs ``L, seg, masses, act, sen`` (as :func:`element_oracle`), ``delta``,
        ``ddelta`` (6), ``theta, dtheta, dX0, dY0, v_a``; outputs ``T``, ``W``, ``v_s``.
        Used to check the matrix form (8) of T term by term.
    """
    e = _energies(n_segments, actuator_poling, sensor_poling, "corrected")
    m = e["motion"]
    names = ["L", "seg", "masses", "act", "sen", "delta", "ddelta", "theta", "dtheta", "dX0", "dY0", "v_a"]
    args = [e["L"], e["seg"], e["masses"], e["act"], e["sen"], e["q"], e["qd"], m["theta"],
            m["dtheta"], m["dX0"], m["dY0"], e["va"]]
    return ca.Function("element_energy", args, [e["T"], e["W"], e["v_s"]], names, ["T", "W", "v_s"])


def tangent_stiffness_oracle(n_segments: int = 1, sensor_poling: str = "reverse") -> ca.Function:
    """Hessian of the element's strain energy with the nonlinear strain ``U' + 1/2 V'^2``.

    The judge of the geometric stiffness: about a state ``delta`` of uniform axial strain
    and no transverse displacement it must equal ``K + eps0 K_geo`` of the runtime element.

    Parameters
    ----------
    n_segments : int
        Number of uniform segments.
    sensor_poling : {"reverse", "same"}
        Poling of the sensor pair (its eq. (4c) stiffening strains nonlinearly too).

    Returns
    -------
    casadi.Function
        Inputs ``L``, ``seg``, ``sen`` (as :func:`element_oracle`) and ``delta`` (6); output
        ``K_t`` (6x6), the Hessian of W in ``delta`` at zero actuator voltage.
    """
    e = _energies(n_segments, "reverse", sensor_poling, "corrected", strain="nonlinear")
    W = ca.substitute(e["W"], e["va"], 0)
    K_t = ca.hessian(W, e["q"])[0]
    return ca.Function("tangent_stiffness_oracle", [e["L"], e["seg"], e["sen"], e["q"]],
                       [ca.densify(K_t)], ["L", "seg", "sen", "delta"], ["K_t"])
