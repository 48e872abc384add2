"""Rigid-body kinematics of the four-bar at constant crank speed (vectorised over angles).

Conventions (DESIGN.md): O = (0, 0), C = (g, 0); crank O->A, coupler A->B, follower C->B;
link angles from +X, counter-clockwise; the open branch is the one with the coupler above
the ground line at crank angle 90 deg (B to the left of the direction A->C). The crank turns
at constant speed ``omega`` (its angular acceleration is zero).

Loop closure ``A + r2 e(theta2) = C + r3 e(theta3)`` is solved in closed form; angular
velocities and accelerations from its first and second time derivatives (2x2 linear
systems solved by Cramer's rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.parameters import LINK_NAMES, Config


@dataclass(frozen=True)
class LinkMotion:
    """Angle, angular velocity and angular acceleration of one link, arrays of shape (n,)."""

    angle: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


@dataclass(frozen=True)
class PointMotion:
    """Position, velocity and acceleration of a material point, arrays of shape (n, 2)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class FrameMotion:
    """Motion of an element's local frame (its first node and the link direction).

    ``X0, Y0`` position of the frame origin, ``dX0, dY0`` velocity, ``ddX0, ddY0``
    acceleration, ``theta, dtheta, ddtheta`` the frame angle and its rates; shape (n,).
    """

    X0: np.ndarray
    Y0: np.ndarray
    dX0: np.ndarray
    dY0: np.ndarray
    ddX0: np.ndarray
    ddY0: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    ddtheta: np.ndarray


def _e(a: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _eperp(a: np.ndarray) -> np.ndarray:
    return np.stack([-np.sin(a), np.cos(a)], axis=-1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


@dataclass(frozen=True)
class FourBar:
    """Rigid four-bar: crank ``r1``, coupler ``r2``, follower ``r3``, ground ``g`` (metres)."""

    r1: float
    r2: float
    r3: float
    g: float

    @classmethod
    def from_config(cls, cfg: Config) -> FourBar:
        """The four-bar of a parameter file."""
        L = cfg.links
        return cls(L.crank.length, L.coupler.length, L.follower.length, cfg.geometry.ground_length)

    def length(self, link: str) -> float:
        """Length of a moving link in metres."""
        return {"crank": self.r1, "coupler": self.r2, "follower": self.r3}[link]

    def links(self, crank_angle, omega: float) -> dict[str, LinkMotion]:
        """Angles and rates of crank, coupler and follower at crank angles (rad), speed omega.

        Parameters
        ----------
        crank_angle : array_like
            Crank angles in radians, any shape ``(n,)`` (scalars are promoted).
        omega : float
            Constant crank speed in rad/s (its sign gives the direction).
        """
        t1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
        A = self.r1 * _e(t1)
        d = np.array([self.g, 0.0]) - A  # A -> C
        dist = np.hypot(d[..., 0], d[..., 1])
        cos_g = (self.r2**2 + dist**2 - self.r3**2) / (2.0 * self.r2 * dist)
        if np.any(np.abs(cos_g) > 1.0 + 1e-12):
            raise ValueError("loop does not close at some crank angle")
        gamma = np.arccos(np.clip(cos_g, -1.0, 1.0))
        t2 = np.arctan2(d[..., 1], d[..., 0]) + gamma  # B to the left of A->C: open branch
        B = A + self.r2 * _e(t2)
        rel = B - np.array([self.g, 0.0])
        t3 = np.arctan2(rel[..., 1], rel[..., 0])
        w1 = np.full_like(t1, float(omega))
        # r1 w1 e1p + r2 w2 e2p - r3 w3 e3p = 0
        e1p, e2p, e3p = _eperp(t1), _eperp(t2), _eperp(t3)
        rhs = -self.r1 * w1[:, None] * e1p
        det = _cross(self.r2 * e2p, -self.r3 * e3p)
        w2 = _cross(rhs, -self.r3 * e3p) / det
        w3 = _cross(self.r2 * e2p, rhs) / det
        # second derivative: r2 a2 e2p - r3 a3 e3p = r1 w1^2 e1 + r2 w2^2 e2 - r3 w3^2 e3
        rhs2 = (
            self.r1 * (w1**2)[:, None] * _e(t1)
            + self.r2 * (w2**2)[:, None] * _e(t2)
            - self.r3 * (w3**2)[:, None] * _e(t3)
        )
        a2 = _cross(rhs2, -self.r3 * e3p) / det
        a3 = _cross(self.r2 * e2p, rhs2) / det
        return {
            "crank": LinkMotion(t1, w1, np.zeros_like(t1)),
            "coupler": LinkMotion(t2, w2, a2),
            "follower": LinkMotion(t3, w3, a3),
        }

    def origin(self, link: str, crank_angle, omega: float) -> PointMotion:
        """Motion of a link's first node (O, A or C)."""
        t1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
        n = t1.shape[0]
        if link == "crank":
            z = np.zeros((n, 2))
            return PointMotion(z, z.copy(), z.copy())
        if link == "follower":
            z = np.zeros((n, 2))
            return PointMotion(np.tile([self.g, 0.0], (n, 1)), z, z.copy())
        return self.point("crank", self.r1, t1, omega)

    def point(self, link: str, s, crank_angle, omega: float) -> PointMotion:
        """Motion of the point at distance `s` (m) from a link's first node along the link."""
        if link not in LINK_NAMES:
            raise ValueError(f"unknown link {link!r}")
        lm = self.links(crank_angle, omega)[link]
        o = self.origin(link, crank_angle, omega)
        e, ep = _e(lm.angle), _eperp(lm.angle)
        s = float(s)
        pos = o.position + s * e
        vel = o.velocity + s * lm.omega[:, None] * ep
        acc = (
            o.acceleration
            + s * lm.alpha[:, None] * ep
            - s * (lm.omega**2)[:, None] * e
        )
        return PointMotion(pos, vel, acc)

    def frame(self, link: str, s0: float, crank_angle, omega: float) -> FrameMotion:
        """Motion of the local frame of an element whose first node is at distance `s0`."""
        lm = self.links(crank_angle, omega)[link]
        p = self.point(link, s0, crank_angle, omega)
        return FrameMotion(
            p.position[:, 0], p.position[:, 1],
            p.velocity[:, 0], p.velocity[:, 1],
            p.acceleration[:, 0], p.acceleration[:, 1],
            lm.angle, lm.omega, lm.alpha,
        )
