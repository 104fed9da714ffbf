"""The deadband surrogate: the links' angles and speeds behind the cables' deadbands and the joint
stops, a tanh net g for what moves a free link. ``net_inputs`` and ``deadband_step`` are the model's
step, written once on operations numpy and torch share: the surrogate runs them on numpy arrays
(with the step's own derivative, ``DeadbandSurrogate.step_and_jacobians``), the identification
(``agents.sysid.deadband``) trains g through them on torch tensors."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.surrogates.link_state import LinkState
from agents.surrogates.nets import TanhNet, as_inputs
from cdra_gym.physics import COUPLING, JOINTS, ArmParams
from cdra_gym.physics.chain import namespace, tip, tip_jacobian


def net_inputs(phi: Any, w: Any, u: Any) -> Any:
    """g's inputs z = (q, omega, u - phi), (..., 9), for link angles phi, speeds w and pulley angles
    u (..., 3) (numpy or torch); q the relative joint angles of phi."""
    xp = namespace(phi)
    return xp.concat([_relative(phi), w, u - phi], -1)


def deadband_step(phi: Any, w_f: Any, u: Any, backlash: float, joint_limit: float, dt: float) -> tuple[Any, ...]:
    """Steps 2 to 5 of ``DeadbandSurrogate``'s step from link angles phi (..., 3) with the free
    speeds w_f = omega + g and pulley angles u (numpy or torch): (phi_f, the links coasting; q_p,
    the joint angles after the play operator; phi', omega')."""
    xp = namespace(phi)
    half = backlash / 2
    phi_f = phi + dt * w_f
    q_p = _relative(xp.maximum(xp.minimum(phi_f, u + half), u - half))
    phi_n = xp.cumsum(xp.clip(q_p, -joint_limit, joint_limit), -1)
    return phi_f, q_p, phi_n, (phi_n - phi) / dt


def _relative(phi: Any) -> Any:
    """The relative joint angles of link angles phi (..., 3)."""
    xp = namespace(phi)
    if xp is np:  # the same differences, bit for bit (products by 0 and +-1), at a fifth of np.diff's cost
        return phi @ JOINTS.T
    return xp.diff(phi, 1, -1, xp.zeros_like(phi[..., :1]))


class DeadbandSurrogate(LinkState):
    """A state-space model of the links behind their deadbands, for worlds where the end effector
    is no function of the pulley angles (the horizontal arm, gravity 0).

    State ``x`` (6,): the absolute link angles phi (rad) and their speeds omega (rad/s), C, B, A.
    One control step with the pulley angles ``u`` (3,) after it:

    1. omega_f = omega + g(q, omega, u - phi): a tanh net g for what moves a free link (joint
       friction, the reaction of the other links along the chain; and gravity where there is some),
       q = the relative joint angles of phi;
    2. phi_f = phi + dt omega_f, the links coasting;
    3. the play operator: phi_p = clip(phi_f, u - backlash/2, u + backlash/2), each cable holding
       its link inside its deadband (the cables are stiff and overdamped, so an engaged link moves
       with its pulley);
    4. the joint stops: the relative angles of phi_p clipped to +-joint_limit, giving phi';
    5. omega' = (phi' - phi) / dt.

    The output is the end effector of the new state, y = forward_kinematics(q'). Every piece but
    g is the plant's known geometry (``arch``: backlash, joint_limit, link_length, dt, from the
    ArmParams the model was fitted on).

    Args:
        net: g, a ``TanhNet`` 9 -> H -> 3 (rad/s per step).
        arch: backlash, joint_limit, link_length and dt of the world (floats).
        metadata: the JSON metadata, kept as ``self.metadata``.
    """

    kind = "deadband"
    n_state = 6
    CONSTANTS = ("backlash", "joint_limit", "link_length", "dt")
    """The ArmParams-derived constants of the model (``dt`` is ``control_dt``)."""

    def __init__(self, net: TanhNet, arch: Mapping[str, float], metadata: dict[str, Any] | None = None) -> None:
        if (net.n_in, net.n_out) != (9, 3):
            raise ValueError(f"the deadband net maps 9 -> 3, got {net.n_in} -> {net.n_out}")
        missing = [k for k in self.CONSTANTS if k not in arch]
        if missing:
            raise ValueError(f"deadband architecture lacks {missing}")
        self.net = net
        self.backlash, self.joint_limit, self.link_length, self.dt = (float(arch[k]) for k in self.CONSTANTS)
        self.metadata = dict(metadata or {})
        w1, k1, b1, w2, b2, y0 = net._folded
        self._w1, self._c1, self._w2, self._c2 = w1, b1 - k1, w2, b2 + y0

    @classmethod
    def for_params(cls, net: TanhNet, params: ArmParams, metadata: dict[str, Any] | None = None) -> DeadbandSurrogate:
        """The model for the world of ``params``."""
        arch = {"backlash": params.backlash, "joint_limit": params.joint_limit}
        arch.update(link_length=params.link_length, dt=params.control_dt)
        return cls(net, arch, metadata)

    # -------------------------------------------------------------------- one step
    def _step(self, x: np.ndarray, u: np.ndarray, jac: bool) -> tuple[np.ndarray, Any, Any]:
        # the step of ``deadband_step`` with g the folded net, and its derivative (the NN-MPC runs
        # it Np times a step: preallocated blocks for the Jacobian)
        phi, w = x[:3], x[3:]
        a = np.tanh(self._w1 @ net_inputs(phi, w, u) + self._c1)
        w_f = w + self._w2 @ a + self._c2
        phi_f, q_p, phi_n, w_n = deadband_step(phi, w_f, u, self.backlash, self.joint_limit, self.dt)
        x_n = np.empty(6)
        x_n[:3] = phi_n
        x_n[3:] = w_n
        if not jac:
            return x_n, None, None
        dt, lim = self.dt, self.joint_limit
        lo, hi = u - self.backlash / 2, u + self.backlash / 2
        dz = (self._w2 * (1.0 - a * a)) @ self._w1  # d g / d z, (3, 9)
        # z = [D phi, w, u - phi]: d g / d phi, d w, d u
        free = ((phi_f > lo) & (phi_f < hi)).astype(float)
        inside = (np.abs(q_p) < lim).astype(float)
        stops = COUPLING @ (inside[:, None] * _DIFF)  # d phi' / d phi_p
        # d phi_f / d (phi, w), d u; then the clips
        f_x = np.empty((3, 6))
        f_x[:, :3] = _EYE3 + dt * (dz[:, :3] @ _DIFF - dz[:, 6:])
        f_x[:, 3:] = dt * (_EYE3 + dz[:, 3:6])
        p_u = (free * dt)[:, None] * dz[:, 6:]
        p_u[_DIAG3] += 1.0 - free
        n_x = stops @ (free[:, None] * f_x)
        n_u = stops @ p_u
        a_mat = np.empty((6, 6))
        a_mat[:3] = n_x
        a_mat[3:] = n_x / dt
        a_mat[3:, :3] -= _EYE3 / dt
        b_mat = np.empty((6, 3))
        b_mat[:3] = n_u
        b_mat[3:] = n_u / dt
        return x_n, a_mat, b_mat

    def _check(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be a finite state of shape (6,) (phi, omega), got {x.shape}")
        return x, as_inputs(u, 3, "u")[0].reshape(3)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state (6,) after one control step from x (6,) with pulley angles u (3,) after it."""
        return self._step(*self._check(x, u), jac=False)[0]

    def step_and_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``step(x, u)`` with ``jacobians(x, u)`` in one pass: (x' (6,), d x'/d x (6, 6), d x'/d u (6, 3))."""
        return self._step(*self._check(x, u), jac=True)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d x' / d x (6, 6) and d x' / d u (6, 3) of ``step(x, u)`` (analytic; the clips
        contribute their active branch, as everywhere but on a deadband edge or a stop)."""
        _, a_mat, b_mat = self._step(*self._check(x, u), jac=True)
        return a_mat, b_mat

    # -------------------------------------------------------------------- horizons
    def simulate(self, x0: np.ndarray, u_seq: np.ndarray, states: bool = False) -> np.ndarray:
        """Free run from x0 (6,) with pulley angles u_1..u_N (N, 3): outputs y_1..y_N (N, 2) in m,
        or the states x_1..x_N (N, 6) with ``states``."""
        x = self._check(x0, np.zeros(3))[0]
        u_seq = np.atleast_2d(as_inputs(u_seq, 3, "u_seq")[0])
        xs = np.empty((len(u_seq), 6))
        for k, u in enumerate(u_seq):
            x = self._step(x, u, jac=False)[0]
            xs[k] = x
        return xs if states else self.output(xs)

    def linearise(self, x0: np.ndarray, u_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Free run from x0 along u_1..u_N (N, 3) and its sensitivity: y_1..y_N (N, 2) and
        d y_k / d u_j (N, 2, N, 3), zero for j > k, as an MPC linearises along its horizon."""
        x = self._check(x0, np.zeros(3))[0]
        u_seq = np.atleast_2d(as_inputs(u_seq, 3, "u_seq")[0])
        n = len(u_seq)
        ys = np.empty((n, 2))
        jac = np.zeros((n, 2, n, 3))
        sens = np.zeros((6, 3 * n))  # d x_k / d (u_1..u_N)
        ll = self.link_length
        for k, u in enumerate(u_seq):
            x, a_mat, b_mat = self._step(x, u, jac=True)
            sens[:, : 3 * k] = a_mat @ sens[:, : 3 * k]
            sens[:, 3 * k : 3 * k + 3] = b_mat
            phi = x[:3]
            c_mat = tip_jacobian(phi, ll)
            ys[k] = tip(phi, ll)
            jac[k, :, : k + 1] = (c_mat @ sens[:3, : 3 * k + 3]).reshape(2, k + 1, 3)
        return ys, jac

    def state_dict(self) -> dict[str, np.ndarray]:
        return self.net.state_dict("net.")

    def architecture(self) -> dict[str, Any]:
        return {
            "type": "deadband state space: x = (phi, omega); omega += g(q, omega, u - phi); "
            "phi = stops(clip(phi + dt omega, u - backlash/2, u + backlash/2)); y = FK(phi)",
            "n_state": 6,
            "hidden": self.net.hidden,
            **{k: getattr(self, k) for k in self.CONSTANTS},
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> DeadbandSurrogate:
        arch = metadata["architecture"]
        return cls(TanhNet.from_state_dict(sd, "net.", (9, int(arch["hidden"]), 3)), arch, metadata)


_DIFF = JOINTS
_EYE3 = np.eye(3)
_DIAG3 = np.diag_indices(3)
