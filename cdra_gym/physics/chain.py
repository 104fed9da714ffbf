"""The rigid chain of links C, B, A on the fixed base link D: its equations, written once.

Angles: q the relative joint angles, phi = cumsum(q) the absolute link angles (``kinematics``).
Link i is a rigid body of mass m_i whose centre of gravity lies r_i from its pivot along the link,
with moment I_i about that centre; every link is L long. In the absolute link angles,

    M_ij(phi) = K_ij cos(phi_i - phi_j) + delta_ij I_i      the mass matrix
    h_i(phi, omega) = sum_j K_ij sin(phi_i - phi_j) omega_j^2   the centripetal terms
    Q_i(phi) = -g s_i cos(phi_i)                              gravity

with n_i the mass outboard of link i's far pivot, K_ii = m_i r_i^2 + n_i L^2, K_ij = (m_j r_j +
n_j L) L for i < j, and the levers s_i = m_i r_i + n_i L; the free chain moves by
M omega' = Q - h (plus the cables, the stops and the joint friction). The end effector is
``tip(phi)`` = (L + L sum_i cos phi_i, L sum_i sin phi_i).

A ``Chain`` holds K, I, s and L: ``Chain.of_arm`` the plant's (link A and the payload one rigid body,
``ArmBodies``, as pymunk simulates it), ``Chain.in_link_units`` the chain surrogate's (in units of a
link's mass m and length L, the payload a point at the tip: linear in the identified ratios). The
plant's compiled kernels (``cdra_gym.physics.kernels``) take ``Chain.metric`` and
``ArmBodies.gravity_row`` as their constant rows and evaluate the same three equations inline.

``tip``, ``tip_jacobian`` and the namespace helpers work on numpy arrays and on torch tensors alike
(the system identification trains through them).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from cdra_gym.physics.params import ArmParams


def namespace(x: Any) -> Any:
    """The array module of ``x``: torch for a torch tensor, else numpy. Only functions that both
    spell alike are used on it, with positional arguments (cos, sin, stack, concat, cumsum, diff,
    minimum, maximum, clip, zeros_like)."""
    if type(x).__module__.startswith("torch"):
        return sys.modules["torch"]
    return np


# ---------------------------------------------------------------------------------- the bodies
@dataclass(frozen=True)
class ArmBodies:
    """The plant's three rigid bodies: links C, B, A, link A carrying the point payload at its tip
    (one body, its centre of gravity shifted towards the tip and its moment about that centre)."""

    masses: tuple[float, float, float]
    """m_i, in kg."""
    offsets: tuple[float, float, float]
    """Centre of gravity along the link from its middle, in m."""
    moments: tuple[float, float, float]
    """I_i about the centre of gravity, in kg m^2."""
    length: float
    """L, in m."""

    @classmethod
    def of(cls, p: ArmParams) -> ArmBodies:
        m, mp, half = p.link_mass, p.payload_mass, p.link_length / 2
        m2 = m + mp
        xc = mp * half / m2
        moment = p.link_moment
        return cls(
            (m, m, m2), (0.0, 0.0, xc), (moment, moment, moment + m * xc**2 + mp * (half - xc) ** 2), p.link_length
        )

    @property
    def reach(self) -> tuple[float, float, float]:
        """r_i, the pivot to the centre of gravity, in m."""
        half = self.length / 2
        r0, r1, r2 = (half + x for x in self.offsets)
        return r0, r1, r2

    def outboard(self) -> tuple[float, float, float]:
        """n_i, the mass beyond link i's far pivot, in kg."""
        m0, m1, m2 = self.masses
        return m1 + m2, m2, 0.0

    def lever_matrix(self) -> np.ndarray:
        """K (3, 3) in kg m^2 (the module's docstring)."""
        (m0, m1, m2), (r0, r1, r2), length = self.masses, self.reach, self.length
        n0, n1, n2 = self.outboard()
        k01 = (m1 * r1 + n1 * length) * length
        k02 = k12 = (m2 * r2 + n2 * length) * length
        return np.array(
            [
                [m0 * r0**2 + n0 * length**2, k01, k02],
                [k01, m1 * r1**2 + n1 * length**2, k12],
                [k02, k12, m2 * r2**2 + n2 * length**2],
            ]
        )

    def gravity_row(self, gravity: float) -> tuple[float, float, float]:
        """g s_i, in N m, as the plant's kernels take it (gravity on phi_i is -g s_i cos(phi_i)).
        Rounded as the recorded trajectories were made: g (m_i r_i + n_i L), and g m_2 r_2 for link A."""
        (m0, m1, m2), (r0, r1, r2), length = self.masses, self.reach, self.length
        n0, n1, _ = self.outboard()
        return gravity * (m0 * r0 + n0 * length), gravity * (m1 * r1 + n1 * length), gravity * m2 * r2


# ---------------------------------------------------------------------------------- the chain
@dataclass(frozen=True, eq=False)
class Chain:
    """The coefficients of the chain's equations (the module's docstring) and the equations."""

    k: np.ndarray
    """K (3, 3), symmetric."""
    moments: np.ndarray
    """I (3,), each body's moment about its centre of gravity."""
    levers: np.ndarray
    """s (3,): gravity on phi_i is -g s_i cos(phi_i)."""
    length: float
    """L."""

    @classmethod
    def of_arm(cls, p: ArmParams) -> Chain:
        """The plant's chain in SI units. The levers are taken from the links and the payload apart,
        s_i = m L/2 + (links and payload beyond link i) L (the NN-MPC's stored results were made
        with this rounding; ``ArmBodies.gravity_row`` is the kernels')."""
        bodies = ArmBodies.of(p)
        m, mp = p.link_mass, p.payload_mass
        outboard = np.array([2 * m + mp, m + mp, mp])
        levers = np.full(3, m) * p.link_length / 2 + outboard * p.link_length
        return cls(bodies.lever_matrix(), np.array(bodies.moments), levers, p.link_length)

    @classmethod
    def in_link_units(cls, inertia: float, payload: float) -> Chain:
        """The chain in units of a link's mass m and length L: three equal bars of moment
        ``inertia`` (m L^2) about their centres and a point payload of ``payload`` m at the tip of
        link A. K and s are sums over the bodies of (lever of i)(lever of j) and (lever of i),
        levers 1 for a link inboard of the body, 1/2 for a bar's own centre and 1 for the payload,
        so both are linear in ``payload`` (the identification's least squares)."""
        k = np.zeros((3, 3))
        s = np.zeros(3)
        for body in range(3):
            lever = np.array([1.0 if i < body else (0.5 if i == body else 0.0) for i in range(3)])
            k += np.outer(lever, lever)
            s += lever
        k += payload * np.ones((3, 3))
        s += payload
        return cls(k, np.full(3, float(inertia)), s, 1.0)

    @property
    def metric(self) -> tuple[float, float, float, float, float, float]:
        """The constant parts of M: (M_00, M_11, M_22, K_01, K_02, K_12), M_ij = K_ij cos(phi_i - phi_j)."""
        k, i = self.k, self.moments
        return (
            float(k[0, 0] + i[0]),
            float(k[1, 1] + i[1]),
            float(k[2, 2] + i[2]),
            float(k[0, 1]),
            float(k[0, 2]),
            float(k[1, 2]),
        )

    def mass_matrix(self, phi: np.ndarray) -> np.ndarray:
        """M (..., 3, 3) at absolute link angles phi (..., 3)."""
        return self._with_cosines(np.cos(_differences(phi)))

    def joint_mass_terms(self, q_b: float, q_a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M and its derivatives along the joint angles of B and A, (M, dM/dq_B, dM/dq_A), at joint
        angles q_B, q_A (M depends on no other): phi_0 - phi_1 = -q_B, phi_0 - phi_2 = -(q_B + q_A),
        phi_1 - phi_2 = -q_A."""
        c01, c02, c12 = math.cos(q_b), math.cos(q_b + q_a), math.cos(q_a)
        s01, s02, s12 = -math.sin(q_b), -math.sin(q_b + q_a), -math.sin(q_a)
        cosines = np.array([[1.0, c01, c02], [c01, 1.0, c12], [c02, c12, 1.0]])
        d_b = np.array([[0.0, s01, s02], [s01, 0.0, 0.0], [s02, 0.0, 0.0]])
        d_a = np.array([[0.0, 0.0, s02], [0.0, 0.0, s12], [s02, s12, 0.0]])
        return self._with_cosines(cosines), self.k * d_b, self.k * d_a

    def centripetal(self, phi: np.ndarray, w: np.ndarray) -> np.ndarray:
        """h (..., 3) at absolute link angles phi and speeds w (..., 3)."""
        return np.einsum("...ij,...j->...i", self.k * np.sin(_differences(phi)), w * w)

    def gravity_torques(self, phi: np.ndarray, gravity: float) -> np.ndarray:
        """Q (..., 3), gravity's generalised torque on the absolute link angles phi (..., 3)."""
        return -gravity * self.levers * np.cos(phi)

    def inverse_dynamics(self, phi: np.ndarray, w: np.ndarray, a: np.ndarray, gravity: float) -> np.ndarray:
        """M a + h - Q (..., 3): the generalised force the free chain needs for the accelerations a
        at angles phi and speeds w (each (..., 3)); zero along its own motion."""
        m_a = np.einsum("...ij,...j->...i", self.mass_matrix(phi), a)
        return m_a + self.centripetal(phi, w) - self.gravity_torques(phi, gravity)

    def _with_cosines(self, cosines: np.ndarray) -> np.ndarray:
        # M = K o C + diag(I) with C_ij = cos(phi_i - phi_j)
        return self.k * cosines + self.moments * np.eye(3)


def _differences(phi: np.ndarray) -> np.ndarray:
    """phi_i - phi_j, (..., 3, 3)."""
    return phi[..., :, None] - phi[..., None, :]


# ---------------------------------------------------------------------------------- kinematics
def tip(phi: Any, length: float) -> Any:
    """The end effector (..., 2), in m, at absolute link angles phi (..., 3) (numpy or torch)."""
    xp = namespace(phi)
    return xp.stack([length + length * xp.cos(phi).sum(-1), length * xp.sin(phi).sum(-1)], -1)


def tip_jacobian(phi: np.ndarray, length: float) -> np.ndarray:
    """d tip / d phi, (..., 2, 3), at absolute link angles phi (..., 3)."""
    return np.stack([-length * np.sin(phi), length * np.cos(phi)], axis=-2)


def joint_jacobian(phi: np.ndarray, length: float) -> np.ndarray:
    """d tip / d q, (..., 2, 3), at absolute link angles phi (..., 3): column j sums the columns of
    ``tip_jacobian`` of the links from j out (phi_i moves with every q_j, j <= i)."""
    return np.cumsum(tip_jacobian(phi, length)[..., ::-1], axis=-1)[..., ::-1]


def pivots(phi: np.ndarray, length: float) -> np.ndarray:
    """The base, the pivots of C, B, A and the end effector, (5, 2) in m, at absolute angles phi (3,)."""
    pts = [np.zeros(2), np.array([length, 0.0])]
    for a in phi:
        pts.append(pts[-1] + length * np.array([np.cos(a), np.sin(a)]))
    return np.array(pts)
