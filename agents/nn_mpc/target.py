"""The MPC's input target, the u_ref(t+j) its input weight pulls towards (Table 3's "Target").

Two steps behind one interface (``InputTarget``): ``NominalTarget``, Table 3's "nominal", the
pulley angles at the first step held over the horizon; and ``ReferenceTarget``, the static
surrogate inverted along the previewed reference (``ReferenceInverse``): the feed-forward that also
moves the arm off the stretched, singular home pose. Both work in the plant's pulley angles; the
inverse works in the surrogate's (the plant's less the model's input shift, ``holding_offset``).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from agents.nn_mpc.predictors import value_and_jacobian
from cdra_gym.physics.kinematics import COUPLING


class InputTarget(Protocol):
    """The input target of an episode: started at the first step, then one window per step."""

    def reset(self, u0: np.ndarray, rest: np.ndarray, shift: np.ndarray) -> None:
        """Start at the measured pulley angles u0 (rad); ``rest``: those with every joint at 0;
        ``shift``: the model's input shift there (rad)."""

    def window(self, reference: np.ndarray, first: int, shift: np.ndarray) -> np.ndarray:
        """Targets (len(reference), 3), rad, for the reference points first, first + 1, ... (indices),
        with the model's input shift ``shift`` at the measured pose."""


class NominalTarget:
    """Table 3's "Target: nominal": the pulley angles at the first step (the operating point at reset)."""

    def reset(self, u0: np.ndarray, rest: np.ndarray, shift: np.ndarray) -> None:
        self._u = np.asarray(u0, float).copy()

    def window(self, reference: np.ndarray, first: int, shift: np.ndarray) -> np.ndarray:
        return np.tile(self._u, (len(reference), 1))


class ReferenceTarget:
    """The static surrogate inverted along the previewed reference (``ReferenceInverse``), in the
    surrogate's inputs, shifted back to the plant's."""

    def __init__(self, inverse: ReferenceInverse) -> None:
        self.inverse = inverse

    def reset(self, u0: np.ndarray, rest: np.ndarray, shift: np.ndarray) -> None:
        self.inverse.reset(u0 - shift, rest=rest - shift)

    def window(self, reference: np.ndarray, first: int, shift: np.ndarray) -> np.ndarray:
        return self.inverse.window(reference, first) + shift


class ReferenceInverse:
    """Inputs that put a static surrogate on the reference: the MPC's input target u_ref(t+j).

    Each new reference point is inverted by damped Gauss-Newton (Levenberg-Marquardt) warm-started
    from the previous point's solution, so the sequence is continuous and resolves the arm's
    redundancy (3 pulleys, 2 coordinates) smoothly; the window is shifted one point per step, so a
    step costs one inversion. Starting from the stretched home pose (a kinematic singularity where
    bending the arm has no first-order effect on the end effector), this target is what lets a
    controller linearised at u_t see that it must bend the arm.

    Args:
        surrogate: a static surrogate (``predict``, ``jacobian``).
        u_min, u_max: input bounds, rad.
        damping: LM damping towards the previous solution, rad^-2 relative to m^2.
        iterations: largest number of Gauss-Newton steps per point.
        tol: stop when the residual is below this, m.
        null_gain: gain of the pull towards the rest pose's joint angles (differences of neighbouring
            pulley angles, by the cable coupling), taken in the null space of the Jacobian at every
            iteration: the solution is the one with the joints nearest mid-range, and the end
            effector does not move for it. Without it the redundancy drifts; a weak pull (0.02 per
            point) was seen to let a joint run into its stop on the circle.
        max_step: largest change of the target between consecutive points, rad (None: no limit).
            A reference that leaves the stretched home pose at an angle asks for joint speeds that
            grow without bound at the start (the bend goes as the square root of the distance from
            the boundary); a cable acts only at the edges of its deadband, so a link thrown upwards coasts inside its
            backlash until gravity stops it. Limiting the target's speed keeps the arm on its cables.
        joint_bound: keep the joint angles estimated from the pulleys within this, rad (None: no bound).
    """

    def __init__(
        self,
        surrogate: Any,
        u_min: float,
        u_max: float,
        damping: float = 1e-4,
        iterations: int = 12,
        tol: float = 1e-7,
        null_gain: float = 0.5,
        max_step: float | None = None,
        joint_bound: float | None = None,
    ) -> None:
        if getattr(surrogate, "kind", None) != "static":
            raise ValueError("ReferenceInverse needs a static surrogate")
        self.surrogate = surrogate
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.damping = float(damping)
        self.iterations = int(iterations)
        self.tol = float(tol)
        self.null_gain = float(null_gain)
        self.max_step = None if max_step is None else float(max_step)
        self.joint_bound = None if joint_bound is None else float(joint_bound)
        # joint angles are differences of neighbouring pulley angles (the cable coupling): pulling
        # them towards the rest pose's centres the joints, rather than turning the arm back home
        diff = np.linalg.inv(COUPLING)
        self._diff = diff
        self._centring = diff.T @ diff / np.linalg.eigvalsh(diff.T @ diff).max()  # unit largest gain
        self._rest = np.zeros(3)
        self._cache: dict[int, np.ndarray] = {}

    def reset(self, u0: np.ndarray, rest: np.ndarray | None = None) -> None:
        """Start a new window at the inputs u0 (rad); ``rest``: the pulley angles with all joints 0."""
        self._rest = np.asarray(u0 if rest is None else rest, float).copy()
        self._cache = {-1: np.asarray(u0, float).copy()}
        self._last = -1

    def invert(self, r: np.ndarray, u_start: np.ndarray) -> np.ndarray:
        """Inputs u (rad) with f(u) ~ r (m), from u_start, within the bounds: Gauss-Newton on the
        residual plus, in the Jacobian's null space, a pull towards the rest pose's joint angles."""
        u = np.asarray(u_start, float).copy()
        mu_eye = self.damping * np.eye(2)
        tiny = 1e-12 * np.eye(2)
        eye3 = np.eye(3)
        pull_gain = self.null_gain * self._centring
        lo, hi = self.u_min, self.u_max
        for _ in range(self.iterations):
            y, jac = value_and_jacobian(self.surrogate, u)
            e = r - y
            res = math.hypot(e[0], e[1])
            jjt = jac @ jac.T
            # the pull uses the exact null space (undamped), so that it does not move the output
            pull = (eye3 - jac.T @ _inv2(jjt + tiny) @ jac) @ (pull_gain @ (self._rest - u))
            if res < self.tol and abs(pull).max() < 1e-4:  # 0.1 mrad: the target is a soft preference
                break
            u = np.minimum(np.maximum(u + jac.T @ (_inv2(jjt + mu_eye) @ e) + pull, lo), hi)
            if self.joint_bound is not None:
                q = self._diff @ (u - self._rest)
                if abs(q).max() > self.joint_bound:
                    q = np.minimum(np.maximum(q, -self.joint_bound), self.joint_bound)
                    u = np.minimum(np.maximum(self._rest + COUPLING @ q, lo), hi)
        return u

    def window(self, reference: np.ndarray, first: int) -> np.ndarray:
        """Input targets (len(reference), 3) for reference points first, first + 1, ... (indices)."""
        out = np.empty((len(reference), 3))
        for k, r in enumerate(reference):
            idx = first + k
            if idx not in self._cache:
                prev = self._cache.get(idx - 1, self._cache[self._last])
                u_new = self.invert(np.asarray(r, float), prev)
                if self.max_step is not None:
                    u_new = prev + np.clip(u_new - prev, -self.max_step, self.max_step)
                self._cache[idx] = u_new
                self._last = max(self._last, idx)
            out[k] = self._cache[idx]
        for old in [i for i in self._cache if i < first - 1]:
            del self._cache[old]
        return out


def _inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of a 2 x 2 matrix (closed form; numpy's general inverse costs more than the rest)."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return np.array([[m[1, 1], -m[0, 1]], [-m[1, 0], m[0, 0]]]) / det
