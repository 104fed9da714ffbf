"""Prediction models for the MPC: a surrogate linearised at the current operating point.

A predictor turns a surrogate (``kind == "static"``: y = f(u); ``kind == "dynamic"``: NARX
y_{k+1} = F(y history, u history)) into the QP's step data: the free response y_free (inputs held),
the Jacobians A_i, B_i, and the model's estimate of the present output, from which the controller
forms the output-disturbance estimate (offset-free feedback).

Conventions (the plant's, ``agents.sysid``'s and the env's): sample k holds the pulley angles
after step k and the end effector at the same instant, so the newest input in a NARX input
history is u_{k+1}, the one applied during the step that produces y_{k+1} (direct feed-through).

A surrogate here is any object with the API of ``agents.surrogates.Surrogate`` that the predictor
uses: ``kind``, and ``predict``/``jacobian`` (static) or ``na``, ``nb``, ``step``/``jacobians``
(dynamic); a static one with a tanh net (``net``) is evaluated in one pass.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

# ----------------------------------------------------------------------------- the protocol


class Predictor(Protocol):
    """What the NN-MPC asks of its prediction model, each step: take in the measurement, then give
    the QP its step data. ``na`` and ``nb`` are the orders of the linear model the QP is built for
    (``agents.nn_mpc.qp``: A_1..A_na, B_0..B_{nb-1})."""

    na: int
    nb: int

    def reset(self, y0: np.ndarray, u0: np.ndarray) -> None:
        """Start an episode at the measured output y0 (m) and inputs u0 (rad)."""

    def observe(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Take in the measurement (y_t, u_t); return the model's estimate of y_t (m), which the
        disturbance estimator compares with the measurement."""

    def linearise(self, horizon: int, y_model: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free response (horizon, 2) without the disturbance, A (na, 2, 2), B (nb, 2, 3)) at u_t."""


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

    def observe(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Take in the measurement (y_t, u_t); return the model's estimate of y_t (m)."""
        f, self._jac = value_and_jacobian(self.surrogate, u)
        if self.online is not None:
            self.online.update(u, y - f)
            f = f + self.online.correction(u)
        return f

    def linearise(self, horizon: int, y_model: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free response without disturbance (horizon, 2), A (0, 2, 2), B (1, 2, 3)) at the u of
        the last ``observe``."""
        jac = self._jac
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


def _inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of a 2 x 2 matrix (closed form; numpy's general inverse costs more than the rest)."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return np.array([[m[1, 1], -m[0, 1]], [-m[1, 0], m[0, 0]]]) / det


def value_and_jacobian(surrogate: Any, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(u) (2,) and df/du (2, 3) of a static surrogate; in one pass when the surrogate is a tanh
    net (``surrogate.net``, an ``agents.surrogates.TanhNet``), else through its predict and jacobian."""
    net = getattr(surrogate, "net", None)
    if net is not None and hasattr(net, "value_and_jacobian"):
        return net.value_and_jacobian(np.asarray(u, float))
    return np.asarray(surrogate.predict(u), float), np.asarray(surrogate.jacobian(u), float)


def make_predictor(surrogate: Any, online: AffineRLS | None = None) -> StaticPredictor | DynamicPredictor:
    """The predictor for a surrogate's kind ("static" or "dynamic")."""
    kind = getattr(surrogate, "kind", None)
    if kind == "static":
        return StaticPredictor(surrogate, online)
    if kind == "dynamic":
        return DynamicPredictor(surrogate, online)
    raise ValueError(f"surrogate kind must be 'static' or 'dynamic', got {kind!r}")
