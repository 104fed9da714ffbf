"""Prediction models for the MPC: a surrogate linearised at the current operating point.

A predictor turns a surrogate (``kind == "static"``: y = f(u); ``kind == "dynamic"``: NARX
y_{k+1} = F(y history, u history)) into the QP's step data: the free response y_free (inputs held),
the Jacobians A_i, B_i, and the model's estimate of the present output, from which the controller
forms the output-disturbance estimate (offset-free feedback).

Conventions (the plant's, ``agents.sysid``'s and the env's): sample k holds the pulley angles
after step k and the end effector at the same instant, so the newest input in a NARX input
history is u_{k+1}, the one applied during the step that produces y_{k+1} (direct feed-through).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from cdra_gym.physics.kinematics import COUPLING


class Surrogate(Protocol):
    """What the MPC needs from a surrogate (``agents.surrogates``); see there for the full API."""

    kind: str


# ----------------------------------------------------------------------------- online update


class AffineRLS:
    """Recursive least squares on an affine output correction, a linear layer beside the surrogate.

    The corrected model is y = f(u) + Theta^T [u - u_0; 1]: Theta (4 x 2) corrects the surrogate's
    bias and its Jacobian (J + Theta[:3]^T) from the measured residuals y_meas - f(u), with an
    exponential forgetting factor, so that it follows a plant the surrogate was not fitted on.

    Args:
        forgetting: lambda in (0, 1]; the memory is about 1 / (1 - lambda) steps.
        prior: initial covariance (large: trust the data quickly), in (m / rad)^2.
        u0: the centre of the input features, rad.
    """

    def __init__(self, forgetting: float = 0.998, prior: float = 1e-2, u0: np.ndarray | None = None) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        if not prior > 0:
            raise ValueError(f"prior must be > 0, got {prior!r}")
        self.forgetting = float(forgetting)
        self.prior = float(prior)
        self.reset(np.zeros(3) if u0 is None else u0)

    def reset(self, u0: np.ndarray) -> None:
        self.u0 = np.asarray(u0, float).copy()
        self.theta = np.zeros((4, 2))
        self.P = np.eye(4) * self.prior
        self.P[3, 3] = 1.0  # the bias is in m, not m/rad: a wider prior

    def features(self, u: np.ndarray) -> np.ndarray:
        return np.append(np.asarray(u, float) - self.u0, 1.0)

    def update(self, u: np.ndarray, residual: np.ndarray) -> None:
        """One RLS step with the residual y_meas - f(u) (m) measured at inputs u (rad)."""
        phi = self.features(u)
        pphi = self.P @ phi
        gain = pphi / (self.forgetting + phi @ pphi)
        self.theta += np.outer(gain, residual - phi @ self.theta)
        self.P = (self.P - np.outer(gain, pphi)) / self.forgetting
        self.P = 0.5 * (self.P + self.P.T)

    def correction(self, u: np.ndarray) -> np.ndarray:
        """The output correction at u, m, shape (2,)."""
        return self.features(u) @ self.theta

    @property
    def jacobian_correction(self) -> np.ndarray:
        """d(correction)/du, (2, 3)."""
        return self.theta[:3].T


# ----------------------------------------------------------------------------- predictors


class StaticPredictor:
    """y_{t+j} = f(u_{t+j}) + d, linearised at u_t: B_0 = df/du(u_t), no output history.

    The free response is the model's output at u_t (the controller adds the disturbance estimate),
    so the QP needs the Jacobian and f(u_t).
    """

    na = 0
    nb = 1

    def __init__(self, surrogate: Any, online: AffineRLS | None = None) -> None:
        if getattr(surrogate, "kind", None) != "static":
            raise ValueError(f"StaticPredictor needs a static surrogate, got kind={getattr(surrogate, 'kind', None)!r}")
        self.surrogate = surrogate
        self.online = online

    def reset(self, y0: np.ndarray, u0: np.ndarray) -> None:
        if self.online is not None:
            self.online.reset(u0)

    def model_output(self, u: np.ndarray) -> np.ndarray:
        """The (corrected) static map at inputs u, m."""
        y = np.asarray(self.surrogate.predict(u), float)
        if self.online is not None:
            y = y + self.online.correction(u)
        return y

    def observe(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Take in the measurement (y_t, u_t); return the model's estimate of y_t (m)."""
        if self.online is not None:
            self.online.update(u, y - np.asarray(self.surrogate.predict(u), float))
        return self.model_output(u)

    def linearise(self, horizon: int, y_model: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free response without disturbance (horizon, 2), A (0, 2, 2), B (1, 2, 3))."""
        jac = np.asarray(self.surrogate.jacobian(u), float)
        if self.online is not None:
            jac = jac + self.online.jacobian_correction
        return np.tile(y_model, (horizon, 1)), np.zeros((0, 2, 2)), jac[None]


class DynamicPredictor:
    """NARX y_{k+1} = F(y_{k-na+1..k}, u_{k-nb+2..k+1}), linearised at the current histories.

    The output history holds the measurements (series-parallel, as the feedback needs); the free
    response and the forced response come from the same linearisation, so the QP's model is one
    affine ARX model per step:  y_{k+1} = c + sum_i A_i y_{k+1-i} + sum_i B_i u_{k+1-i}.
    """

    def __init__(self, surrogate: Any, online: AffineRLS | None = None) -> None:
        if getattr(surrogate, "kind", None) != "dynamic":
            raise ValueError(
                f"DynamicPredictor needs a dynamic surrogate, got kind={getattr(surrogate, 'kind', None)!r}"
            )
        self.surrogate = surrogate
        self.na = int(surrogate.na)
        self.nb = int(surrogate.nb)
        self.online = online
        self._y_hist: np.ndarray | None = None
        self._u_hist: np.ndarray | None = None

    def reset(self, y0: np.ndarray, u0: np.ndarray) -> None:
        # at rest before the start: constant histories
        self._y_hist = np.tile(np.asarray(y0, float), (self.na, 1))
        self._u_hist = np.tile(np.asarray(u0, float), (self.nb, 1))
        if self.online is not None:
            self.online.reset(u0)

    def observe(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Take in (y_t, u_t); return the model's one-step prediction of y_t from step t-1's data."""
        if self._y_hist is None or self._u_hist is None:
            raise RuntimeError("call reset() before observe()")
        self._u_hist = np.vstack([self._u_hist[1:], u])  # newest input u_t (applied in step t-1 -> t)
        y_model = np.asarray(self.surrogate.step(self._y_hist, self._u_hist), float)
        if self.online is not None:
            self.online.update(u, y - y_model)
            y_model = y_model + self.online.correction(u)
        self._y_hist = np.vstack([self._y_hist[1:], y])
        return y_model

    def linearise(self, horizon: int, y_model: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free response (horizon, 2) with u held at u_t, A (na, 2, 2), B (nb, 2, 3))."""
        yh = self._y_hist
        uh = np.vstack([self._u_hist[1:], u])  # the next step's inputs, u_{t+1} = u_t when held
        jy, ju = self.surrogate.jacobians(yh, uh)
        jy, ju = np.asarray(jy, float), np.asarray(ju, float)
        na, nb = self.na, self.nb
        # column blocks are ordered oldest first; A_i multiplies y_{k+1-i}, B_i multiplies u_{k+1-i}
        a = np.stack([jy[:, (na - i) * 2 : (na - i + 1) * 2] for i in range(1, na + 1)]) if na else np.zeros((0, 2, 2))
        b = np.stack([ju[:, (nb - 1 - i) * 3 : (nb - i) * 3] for i in range(nb)])
        if self.online is not None:
            b[0] = b[0] + self.online.jacobian_correction
        y1 = np.asarray(self.surrogate.step(yh, uh), float)
        if self.online is not None:
            y1 = y1 + self.online.correction(u)
        # free response (inputs held at u_t) in the increment form of the same linearisation:
        # y_{k+1} - y_k = sum_i A_i (y_{k+1-i} - y_{k-i}) + sum_i B_i (u_{k+1-i} - u_{k-i})
        ys = np.vstack([yh, np.empty((horizon, 2))])  # ys[na - 1] = y_t, ys[na + j] = y_{t+1+j}
        ys[na] = y1
        us = np.vstack([self._u_hist, np.tile(u, (horizon + 1, 1))])  # us[nb - 1] = u_t
        dus = np.diff(us, axis=0)  # dus[m] = u(m + 1) - u(m) in us indexing
        for j in range(1, horizon):
            k = na + j  # ys index of y_{t+1+j}
            acc = ys[k - 1].copy()
            for i in range(1, na + 1):
                acc += a[i - 1] @ (ys[k - i] - ys[k - i - 1])
            uk = nb + j  # us index of u_{t+1+j}
            for i in range(nb):
                acc += b[i] @ dus[uk - i - 1]
            ys[k] = acc
        return ys[na:].copy(), a, b


def make_predictor(surrogate: Any, online: AffineRLS | None = None) -> StaticPredictor | DynamicPredictor:
    """The predictor for a surrogate's kind ("static" or "dynamic")."""
    kind = getattr(surrogate, "kind", None)
    if kind == "static":
        return StaticPredictor(surrogate, online)
    if kind == "dynamic":
        return DynamicPredictor(surrogate, online)
    raise ValueError(f"surrogate kind must be 'static' or 'dynamic', got {kind!r}")


# ----------------------------------------------------------------------------- input target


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
        null_gain: gain of a step towards the rest pose's joint angles (differences of neighbouring
            pulley angles, by the cable coupling) taken in the null space of the Jacobian per new
            point: it keeps the joints mid-range without moving the end effector; without it the
            redundancy drifts, and was seen to drive a joint into its stop.
        max_step: largest change of the target between consecutive points, rad (None: no limit).
            A reference that leaves the stretched home pose at an angle asks for joint speeds that
            grow without bound at the start (the bend goes as the square root of the distance from
            the boundary); the cables only pull one way, so a link thrown upwards coasts inside its
            backlash until gravity stops it. Limiting the target's speed keeps the arm on its cables.
    """

    def __init__(
        self,
        surrogate: Any,
        u_min: float,
        u_max: float,
        damping: float = 1e-4,
        iterations: int = 30,
        tol: float = 1e-7,
        null_gain: float = 0.02,
        max_step: float | None = None,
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
        # joint angles are differences of neighbouring pulley angles (the cable coupling): pulling
        # them towards the rest pose's centres the joints, rather than turning the arm back home
        diff = np.linalg.inv(COUPLING)
        self._centring = diff.T @ diff
        self._rest = np.zeros(3)
        self._cache: dict[int, np.ndarray] = {}
        self.worst_residual = 0.0

    def reset(self, u0: np.ndarray) -> None:
        self._rest = np.asarray(u0, float).copy()
        self._cache = {-1: self._rest.copy()}
        self._last = -1
        self.worst_residual = 0.0

    def invert(self, r: np.ndarray, u_start: np.ndarray) -> np.ndarray:
        """Inputs u (rad) with f(u) ~ r (m), from u_start, within the bounds."""
        f = self.surrogate
        u = np.asarray(u_start, float).copy()
        mu = self.damping
        if self.null_gain > 0:
            jac = np.asarray(f.jacobian(u), float)
            null = np.eye(3) - jac.T @ np.linalg.solve(jac @ jac.T + mu * np.eye(2), jac)
            u = np.clip(u + self.null_gain * null @ self._centring @ (self._rest - u), self.u_min, self.u_max)
        res = 0.0
        for _ in range(self.iterations):
            e = r - np.asarray(f.predict(u), float)
            res = float(np.hypot(e[0], e[1]))
            if res < self.tol:
                break
            jac = np.asarray(f.jacobian(u), float)
            step = jac.T @ np.linalg.solve(jac @ jac.T + mu * np.eye(2), e)
            u = np.clip(u + step, self.u_min, self.u_max)
        self.worst_residual = max(self.worst_residual, res)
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


# ----------------------------------------------------------------------------- analytic Jacobian


class TanhMLP:
    """A one-hidden-layer tanh net with MATLAB ``mapminmax`` scaling, evaluated in numpy.

    y = unscale(W2 tanh(W1 scale(u) + b1) + b2), where scale maps [x_min, x_max] to [-1, 1] per input
    and unscale maps [-1, 1] back to [y_min, y_max] per output. ``jacobian`` is analytic:
    dy/du = diag(y_gain^-1) W2 diag(1 - h^2) W1 diag(x_gain); measured faster than torch autograd for
    a net this small (``python -m benchmarks.mpc_speed``), and checked against finite differences.

    Args:
        w1: (H, n_in), b1: (H,), w2: (n_out, H), b2: (n_out,): the layers.
        x_min, x_max: (n_in,) input ranges; y_min, y_max: (n_out,) output ranges of the scaling.
    """

    kind = "static"

    def __init__(self, w1, b1, w2, b2, x_min, x_max, y_min, y_max) -> None:
        self.w1, self.b1 = np.asarray(w1, float), np.asarray(b1, float)
        self.w2, self.b2 = np.asarray(w2, float), np.asarray(b2, float)
        x_min, x_max = np.asarray(x_min, float), np.asarray(x_max, float)
        y_min, y_max = np.asarray(y_min, float), np.asarray(y_max, float)
        if self.w1.ndim != 2 or self.w2.ndim != 2 or self.w2.shape[1] != self.w1.shape[0]:
            raise ValueError(f"layer shapes do not chain: w1 {self.w1.shape}, w2 {self.w2.shape}")
        if np.any(x_max <= x_min) or np.any(y_max <= y_min):
            raise ValueError("mapminmax ranges must have max > min for every entry")
        self.x_gain = 2.0 / (x_max - x_min)
        self.x_min = x_min
        self.y_gain = 2.0 / (y_max - y_min)
        self.y_min = y_min
        self._jscale = (self.w2 / self.y_gain[:, None], self.w1 * self.x_gain[None, :])

    def predict(self, u: np.ndarray) -> np.ndarray:
        """End effector (m) for pulley angles u (rad); (3,) or (N, 3)."""
        xs = (np.asarray(u, float) - self.x_min) * self.x_gain - 1.0
        h = np.tanh(xs @ self.w1.T + self.b1)
        return (h @ self.w2.T + self.b2 + 1.0) / self.y_gain + self.y_min

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """dy/du at u (3,), (2, 3), analytic."""
        xs = (np.asarray(u, float) - self.x_min) * self.x_gain - 1.0
        h = np.tanh(self.w1 @ xs + self.b1)
        w2s, w1s = self._jscale
        return (w2s * (1.0 - h * h)) @ w1s

    def torch_module(self):
        """The same net as a torch function of u (for the autograd comparison)."""
        import torch

        w1, b1 = torch.tensor(self.w1), torch.tensor(self.b1)
        w2, b2 = torch.tensor(self.w2), torch.tensor(self.b2)
        xg, xm = torch.tensor(self.x_gain), torch.tensor(self.x_min)
        yg, ym = torch.tensor(self.y_gain), torch.tensor(self.y_min)

        def f(u):
            h = torch.tanh(w1 @ ((u - xm) * xg - 1.0) + b1)
            return (w2 @ h + b2 + 1.0) / yg + ym

        return f
