"""A rigid-chain surrogate: the arm's equations of motion with identified inertia and friction.

The three moving links are a planar chain of equal bars on a fixed base; the cables and the joint
stops are one-sided contacts. Everything is normalised by m L^2 (m, L: a link's mass and length),
so with no gravity only ratios matter and all of them can be identified from recorded motion:

* ``inertia``: a link's moment about its centre / (m L^2) (a solid bar: (1 + (width/L)^2) / 12);
* ``payload``: the point mass at the tip of link A / m;
* ``damping``: the joint friction coefficient / (m L^2), in 1/s.

The equations are the plant's (``cdra_gym.physics.chain``), with the chain in these units
(``Chain.in_link_units``): with phi the absolute link angles, M a = -h - damping D^T D omega + Q,
M the mass matrix, h the centripetal terms, Q gravity (with g / L for g; none without gravity) and
D the joint difference map (q = D phi).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.surrogates.link_state import LinkState
from cdra_gym.physics import JOINTS, ArmParams
from cdra_gym.physics.chain import Chain

_ROWS = np.vstack([np.eye(3), JOINTS])
"""Contact rows: the three cables act on the absolute angles, the three stops on the joint angles."""


class ChainSurrogate(LinkState):
    """The arm as a rigid chain behind its deadbands, for worlds where the end effector is no
    function of the pulley angles (``gravity=0``).

    State ``x`` (6,): the absolute link angles phi (rad) and their speeds omega (rad/s), C, B, A,
    omega the mean speed over the last control step. One control step of ``dt`` with the pulley
    angles ``u`` (3,) after it:

    1. free motion: omega_f = omega + dt a(phi, omega), the chain's equations of motion;
    2. contacts: each cable holds its link within u +- backlash/2 and each stop its joint within
       +-joint_limit; where phi + dt omega_f would leave that range, an inelastic impulse through
       the chain's inverse mass matrix brings it to the edge (sequential impulses, ``iterations``
       sweeps over the six contacts, so an impulse on one link moves the others as the chain does);
    3. phi' = phi + dt omega'.

    The output is the end effector, y = FK(phi'). ``inertia``, ``payload`` and ``damping`` are
    identified (``agents.sysid.chain``); ``backlash``, ``joint_limit``, ``link_length``, ``gravity``
    and ``dt`` are the world's geometry (``arch``).
    """

    kind = "chain"
    n_state = 6
    batched = True
    """``simulate`` takes a batch of initial states and input sequences."""
    jacobian_step = 1e-6
    """Step of the central differences of ``step_and_jacobians`` (rad, rad/s)."""
    CONSTANTS = ("backlash", "joint_limit", "link_length", "gravity", "dt")
    PARAMETERS = ("inertia", "payload", "damping")

    def __init__(
        self,
        parameters: Mapping[str, float],
        arch: Mapping[str, float],
        iterations: int = 30,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        missing = [k for k in (*self.CONSTANTS,) if k not in arch] + [k for k in self.PARAMETERS if k not in parameters]
        if missing:
            raise ValueError(f"chain model lacks {missing}")
        values = {k: float(parameters[k]) for k in self.PARAMETERS}
        if not all(np.isfinite(v) for v in values.values()) or values["inertia"] <= 0:
            raise ValueError(f"chain parameters must be finite with inertia > 0, got {values}")
        if values["payload"] < 0 or values["damping"] < 0:
            raise ValueError(f"chain payload and damping must be >= 0, got {values}")
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
        self.inertia, self.payload, self.damping = (values[k] for k in self.PARAMETERS)
        self.backlash, self.joint_limit, self.link_length, self.gravity, self.dt = (
            float(arch[k]) for k in self.CONSTANTS
        )
        self.iterations = int(iterations)
        self.metadata = dict(metadata or {})
        self.chain = Chain.in_link_units(self.inertia, self.payload)
        self._friction = self.damping * (JOINTS.T @ JOINTS)

    @classmethod
    def for_params(
        cls, parameters: Mapping[str, float], params: ArmParams, metadata: dict[str, Any] | None = None
    ) -> ChainSurrogate:
        """The model with ``parameters`` in the world of ``params``."""
        arch = {"backlash": params.backlash, "joint_limit": params.joint_limit, "link_length": params.link_length}
        arch.update(gravity=params.gravity, dt=params.control_dt)
        return cls(parameters, arch, metadata=metadata)

    @staticmethod
    def physical_parameters(params: ArmParams) -> dict[str, float]:
        """The parameters that ``params``' plant has by construction (to compare identified ones with)."""
        ml2 = params.link_mass * params.link_length**2
        return {
            "inertia": params.link_moment / ml2,
            "payload": params.payload_mass / params.link_mass,
            "damping": params.joint_damping / ml2,
        }

    # -------------------------------------------------------------------- dynamics
    def mass_matrix(self, phi: np.ndarray) -> np.ndarray:
        """M (..., 3, 3) at absolute link angles phi (..., 3), in units of m L^2."""
        return self.chain.mass_matrix(phi)

    def acceleration(self, phi: np.ndarray, w: np.ndarray, m_inv: np.ndarray) -> np.ndarray:
        """The free chain's angular accelerations (..., 3) (rad/s^2)."""
        force = -self.chain.centripetal(phi, w) - w @ self._friction.T
        if self.gravity:
            force = force + self.chain.gravity_torques(phi, self.gravity / self.link_length)
        return np.einsum("...ij,...j->...i", m_inv, force)

    def step_batch(self, phi: np.ndarray, w: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step of a batch: phi, w, u (B, 3) -> phi', w' (B, 3)."""
        dt = self.dt
        m_inv = np.linalg.inv(self.mass_matrix(phi))
        w = w + dt * self.acceleration(phi, w, m_inv)
        half = self.backlash / 2
        lo = np.concatenate([u - half, np.full_like(u, -self.joint_limit)], axis=-1)
        hi = np.concatenate([u + half, np.full_like(u, self.joint_limit)], axis=-1)
        resp = np.einsum("bij,rj->bri", m_inv, _ROWS)  # M^-1 J_r^T per row, (B, 6, 3)
        eff = np.einsum("ri,bri->br", _ROWS, resp)  # J_r M^-1 J_r^T, (B, 6)
        for _ in range(self.iterations):
            moved = False
            for r in range(6):
                pos = (phi + dt * w) @ _ROWS[r]
                dv = np.where(
                    pos < lo[:, r], (lo[:, r] - pos) / dt, np.where(pos > hi[:, r], (hi[:, r] - pos) / dt, 0.0)
                )
                if np.any(dv):
                    moved = True
                    w = w + (dv / eff[:, r])[:, None] * resp[:, r]
            if not moved:
                break
        return phi + dt * w, w

    def step_and_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``step(x, u)`` with its Jacobians: (x' (6,), d x'/d x (6, 6), d x'/d u (6, 3)), by central
        differences of the whole step (``jacobian_step`` apart), all in one batch of 19 steps."""
        x = self._check(x).reshape(6)
        u = _inputs(u)
        h = self.jacobian_step
        pert = np.vstack([np.zeros((1, 9)), h * np.eye(9), -h * np.eye(9)])  # (19, 9): x then u
        xs = x[None] + pert[:, :6]
        phi_n, w_n = self.step_batch(xs[:, :3], xs[:, 3:], u[None] + pert[:, 6:])
        out = np.hstack([phi_n, w_n])
        jac = (out[1:10] - out[10:]).T / (2 * h)  # (6, 9)
        return out[0], jac[:, :6], jac[:, 6:]

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (6,) or x.ndim not in (1, 2) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be a finite state of shape (6,) or (B, 6) (phi, omega), got {x.shape}")
        return x

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state (6,) after one control step from x (6,) with pulley angles u (3,) after it."""
        x = self._check(x).reshape(1, 6)
        u = _inputs(u).reshape(1, 3)
        phi, w = self.step_batch(x[:, :3], x[:, 3:], u)
        return np.concatenate([phi[0], w[0]])

    def simulate(self, x0: np.ndarray, u_seq: np.ndarray, states: bool = False) -> np.ndarray:
        """Free run from x0 (6,) with pulley angles u_1..u_N (N, 3): outputs y_1..y_N (N, 2), or the
        states (N, 6) with ``states``. A batch: x0 (B, 6) and u_seq (B, N, 3) give (B, N, 2 or 6)."""
        x0 = self._check(x0)
        single = x0.ndim == 1
        u_seq = np.asarray(u_seq, dtype=float)
        if single:
            u_seq = u_seq[None]
        x0 = x0.reshape(-1, 6)
        if u_seq.ndim != 3 or u_seq.shape[0] != len(x0) or u_seq.shape[2] != 3 or not np.all(np.isfinite(u_seq)):
            raise ValueError(f"u_seq must be finite (N, 3) (or (B, N, 3) for a batch), got {u_seq.shape}")
        phi, w = x0[:, :3], x0[:, 3:]
        xs = np.empty((len(x0), u_seq.shape[1], 6))
        for k in range(u_seq.shape[1]):
            phi, w = self.step_batch(phi, w, u_seq[:, k])
            xs[:, k, :3], xs[:, k, 3:] = phi, w
        out = xs if states else self.output(xs)
        return out[0] if single else out

    # -------------------------------------------------------------------- files
    def state_dict(self) -> dict[str, np.ndarray]:
        return {k: np.array([getattr(self, k)]) for k in self.PARAMETERS}

    def architecture(self) -> dict[str, Any]:
        return {
            "type": "rigid chain: x = (phi, omega); omega += dt M(phi)^-1 (-h - damping D^T D omega - gravity); "
            "cables (u +- backlash/2) and stops as inelastic one-sided contacts by sequential impulses; y = FK(phi)",
            "n_state": 6,
            "iterations": self.iterations,
            **{k: getattr(self, k) for k in self.CONSTANTS},
            **{k: getattr(self, k) for k in self.PARAMETERS},
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> ChainSurrogate:
        arch = metadata["architecture"]
        return cls(
            {k: float(np.asarray(sd[k]).reshape(-1)[0]) for k in cls.PARAMETERS},
            arch,
            int(arch["iterations"]),
            metadata,
        )


def _inputs(u: np.ndarray) -> np.ndarray:
    arr = np.asarray(u, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"u must be finite pulley angles of shape (3,), got {arr.shape}")
    return arr
