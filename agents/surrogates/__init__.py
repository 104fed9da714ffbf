"""Neural surrogates of the plant, as the NN-MPC uses them (the paper's section 2.3).

Signals, at the 5 ms control step (``ArmParams.control_dt``):

* ``u`` (3,): the pulley angles C, B, A in rad *after* a control step, i.e. the commanded angles
  after the plant's range and rate limits (``ArmState.pulley_angles``);
* ``y`` (2,): the end-effector x, y in m at the same instant (``ArmState.ee_pos``).

``StaticSurrogate`` is the paper's net, y = f(u): 3 -> H tanh -> 2 with MATLAB ``mapminmax``
scaling of inputs and outputs inside. ``DynamicSurrogate`` is a NARX model built around a static
net, y_{k+1} = s(u_{k+1}) + g(r_k, ..., r_{k-na+1}, u_{k+1}, du_{k+1}, ..., du_{k-nb+3}), with
r_j = y_j - s(u_j) the static net's residual and du_j = u_j - u_{j-1}; ``u_hist[-1]`` is the pulley
angle at the same instant as the predicted output (the command of the step being predicted).
``DeadbandSurrogate`` is a state-space model of the links inside their deadbands (absolute link
angles and speeds, the play operator of the backlash and a tanh net for the free links), for worlds
where the end effector is no function of the pulley angles; ``ChainSurrogate`` (``chain.py``) is
the arm's rigid-chain equations of motion behind the same deadbands, with identified inertia,
payload and friction ratios. docs/sysid.md explains the choices and gives the measured errors.

Models are stored as a torch ``state_dict`` (``.pt``) plus JSON metadata beside it (``.json``:
architecture, scalings, the ArmParams they were fitted on, signal definitions, metrics and the
SHA-256 of the ``.pt``); ``load_surrogate`` checks both.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from agents.surrogates.link_state import LinkState
from cdra_gym.physics import COUPLING, JOINTS, ArmParams

FORMAT = "cdra-gym surrogate v1"
MODELS_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_FILES = {
    "static": MODELS_DIR / "static.pt",
    "dynamic": MODELS_DIR / "dynamic.pt",
    "deadband": MODELS_DIR / "deadband-horizontal.pt",
    "chain": MODELS_DIR / "chain-horizontal.pt",
}
"""The shipped default surrogates, reproduced by ``python -m agents.sysid`` (static and dynamic in
the paper's world, deadband and chain in the horizontal one, ``--params '{"gravity": 0}'``)."""

SIGNALS = {
    "u": "pulley angles C, B, A (rad) after the control step: the commanded angles after the plant's "
    "range and rate limits (ArmState.pulley_angles), sampled every control_dt",
    "y": "end-effector x, y (m) at the same instant as u (ArmState.ee_pos)",
    "dt": "control_dt of arm_params (s)",
}


# ---------------------------------------------------------------------------------------- scaling
@dataclass(frozen=True)
class MapMinMax:
    """MATLAB's ``mapminmax``: each row x -> (ymax - ymin) (x - xmin) / (xmax - xmin) + ymin.

    Fitted on the training inputs; [ymin, ymax] = [-1, 1]. A constant row (xmax == xmin) passes
    through shifted by its value, as MATLAB does.
    """

    x_min: np.ndarray
    x_max: np.ndarray
    y_min: float = -1.0
    y_max: float = 1.0

    @classmethod
    def fit(cls, x: np.ndarray) -> MapMinMax:
        """The scaling for data x of shape (N, d)."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] < 1 or not np.all(np.isfinite(x)):
            raise ValueError(f"mapminmax needs a finite (N, d) array, got shape {x.shape}")
        return cls(x.min(axis=0), x.max(axis=0))

    @property
    def gain(self) -> np.ndarray:
        span = self.x_max - self.x_min
        return np.where(span > 0, (self.y_max - self.y_min) / np.where(span > 0, span, 1.0), 1.0)

    def apply(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=float) - self.x_min) * self.gain + self.y_min

    def reverse(self, z: np.ndarray) -> np.ndarray:
        return (np.asarray(z, dtype=float) - self.y_min) / self.gain + self.x_min

    def to_dict(self) -> dict[str, Any]:
        return {"x_min": self.x_min.tolist(), "x_max": self.x_max.tolist(), "y_min": self.y_min, "y_max": self.y_max}


# ---------------------------------------------------------------------------------------- nets
@dataclass(frozen=True)
class TanhNet:
    """Weights of n_in -> H tanh -> n_out in scaled coordinates, with the scalings around it."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    x_scale: MapMinMax
    y_scale: MapMinMax

    @property
    def n_in(self) -> int:
        return int(self.w1.shape[1])

    @property
    def hidden(self) -> int:
        return int(self.w1.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.w2.shape[0])

    @cached_property
    def _folded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        # the scalings folded into the weights once per net: y = W2 tanh(W1 x - k1 + b1) + b2 + y0
        # in physical units, with W1 = w1 gx, k1 = w1 (x0 gx), W2 = w2 / gy, b2 = b2 / gy
        gx, gy = self.x_scale.gain, self.y_scale.gain
        x0 = self.x_scale.x_min - self.x_scale.y_min / gx  # scaled x = (x - x0) gx
        y0 = self.y_scale.x_min - self.y_scale.y_min / gy  # y = z / gy + y0
        return self.w1 * gx[None, :], self.w1 @ (x0 * gx), self.b1, self.w2 / gy[:, None], self.b2 / gy, y0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Outputs (..., n_out) in physical units for inputs (..., n_in)."""
        w1, k1, b1, w2, b2, y0 = self._folded
        return np.tanh(np.asarray(x, dtype=float) @ w1.T - k1 + b1) @ w2.T + b2 + y0

    def value_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output (n_out,) and d output / d x (n_out, n_in) at one input x (n_in,), in one pass."""
        w1, k1, b1, w2, b2, y0 = self._folded
        a = np.tanh(w1 @ np.asarray(x, dtype=float) - k1 + b1)
        return w2 @ a + b2 + y0, (w2 * (1.0 - a * a)) @ w1

    def jacobians(self, x: np.ndarray) -> np.ndarray:
        """d output / d x for inputs x (N, n_in): shape (N, n_out, n_in)."""
        w1, k1, b1, w2, _, _ = self._folded
        a = np.tanh(np.asarray(x, dtype=float) @ w1.T - k1 + b1)
        return np.einsum("oh,nh,hi->noi", w2, 1.0 - a * a, w1)

    def torch_function(self) -> Callable[[Any], Any]:
        """The net as a torch function of one input (n_in,) in physical units, written from the
        stored weights and scalings (not the folded ones), for autograd checks of the Jacobian."""
        import torch

        w1, b1, w2, b2 = (torch.tensor(np.asarray(a, float)) for a in (self.w1, self.b1, self.w2, self.b2))
        xs, ys = self.x_scale, self.y_scale
        xg, xm = torch.tensor(xs.gain), torch.tensor(np.asarray(xs.x_min, float))
        yg, ym = torch.tensor(ys.gain), torch.tensor(np.asarray(ys.x_min, float))

        def f(x: Any) -> Any:
            h = torch.tanh(w1 @ ((x - xm) * xg + xs.y_min) + b1)
            return (w2 @ h + b2 - ys.y_min) / yg + ym

        return f

    def state_dict(self, prefix: str) -> dict[str, np.ndarray]:
        return {
            f"{prefix}hidden_layer.weight": self.w1,
            f"{prefix}hidden_layer.bias": self.b1,
            f"{prefix}output_layer.weight": self.w2,
            f"{prefix}output_layer.bias": self.b2,
            f"{prefix}x_min": self.x_scale.x_min,
            f"{prefix}x_max": self.x_scale.x_max,
            f"{prefix}y_min": self.y_scale.x_min,
            f"{prefix}y_max": self.y_scale.x_max,
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], prefix: str, shape: tuple[int, int, int]) -> TanhNet:
        """Rebuild from arrays; shape = (n_in, hidden, n_out) from the metadata, checked."""
        n_in, hidden, n_out = shape
        expect = {
            "hidden_layer.weight": (hidden, n_in),
            "hidden_layer.bias": (hidden,),
            "output_layer.weight": (n_out, hidden),
            "output_layer.bias": (n_out,),
            "x_min": (n_in,),
            "x_max": (n_in,),
            "y_min": (n_out,),
            "y_max": (n_out,),
        }
        arrays = {}
        for name, shp in expect.items():
            key = prefix + name
            if key not in sd:
                raise KeyError(f"missing tensor {key!r}")
            arr = np.asarray(sd[key], dtype=float)
            if arr.shape != shp:
                raise KeyError(f"tensor {key!r} has shape {arr.shape}, the metadata says {shp}")
            if not np.all(np.isfinite(arr)):
                raise KeyError(f"tensor {key!r} is not finite")
            arrays[name] = arr
        return cls(
            arrays["hidden_layer.weight"],
            arrays["hidden_layer.bias"],
            arrays["output_layer.weight"],
            arrays["output_layer.bias"],
            MapMinMax(arrays["x_min"], arrays["x_max"]),
            MapMinMax(arrays["y_min"], arrays["y_max"]),
        )


def _as_inputs(u: np.ndarray, width: int, name: str) -> tuple[np.ndarray, bool]:
    """u as a float array of shape (width,) or (N, width), and whether it was a single row."""
    arr = np.asarray(u, dtype=float)
    if arr.shape[-1:] != (width,) or arr.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr, arr.ndim == 1


# ---------------------------------------------------------------------------------------- static
class StaticSurrogate:
    """y = f(u): pulley angles (3,) rad -> end effector (2,) m, 3 -> H tanh -> 2 with mapminmax.

    Args:
        net: the weights and scalings (``TanhNet`` with n_in 3 and n_out 2).
        metadata: the JSON metadata (arm_params, metrics, ...), kept as ``self.metadata``.
    """

    kind = "static"

    def __init__(self, net: TanhNet, metadata: dict[str, Any] | None = None) -> None:
        if (net.n_in, net.n_out) != (3, 2):
            raise ValueError(f"a static surrogate maps 3 -> 2, got {net.n_in} -> {net.n_out}")
        self.net = net
        self.metadata = dict(metadata or {})

    @property
    def hidden(self) -> int:
        return self.net.hidden

    def predict(self, u: np.ndarray) -> np.ndarray:
        """End-effector position (m): u (3,) -> (2,), or (N, 3) -> (N, 2)."""
        arr, _ = _as_inputs(u, 3, "u")
        return self.net(arr)

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """dy/du (m/rad) at u (3,): shape (2, 3); for u (N, 3), (N, 2, 3). Analytic."""
        arr, single = _as_inputs(u, 3, "u")
        return self.net.value_and_jacobian(arr)[1] if single else self.net.jacobians(arr)

    def state_dict(self) -> dict[str, np.ndarray]:
        return self.net.state_dict("")

    def architecture(self) -> dict[str, Any]:
        return {"type": "mlp 3-H-2 tanh, mapminmax in and out", "n_in": 3, "hidden": self.hidden, "n_out": 2}

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> StaticSurrogate:
        arch = metadata["architecture"]
        return cls(TanhNet.from_state_dict(sd, "", (3, int(arch["hidden"]), 2)), metadata)


# ---------------------------------------------------------------------------------------- dynamic
class DynamicSurrogate:
    """NARX around a static net: y_{k+1} = s(u_{k+1}) + g(r_k..r_{k-na+1}, u_{k+1}, du_{k+1}..).

    ``y_hist`` (na, 2) holds y_{k-na+1}..y_k and ``u_hist`` (nb, 3) holds u_{k-nb+2}..u_{k+1}, newest
    last: ``u_hist[-1]`` is the pulley angle at the instant of the predicted y_{k+1} (the command of
    the step being predicted, after the rate limit) and ``u_hist[-2]`` the one at y_k. nb >= na + 1
    so that every residual r_j = y_j - s(u_j) in the history has its u_j. The residual net g sees
    the residuals, the newest u and the nb - 1 newest input increments.

    Args:
        static: the inner static net s (3 -> 2).
        residual: the residual net g, n_in = 2 na + 3 + 3 (nb - 1), n_out 2.
        na, nb: output and input history lengths.
        metadata: the JSON metadata, kept as ``self.metadata``.
    """

    kind = "dynamic"

    def __init__(self, static: TanhNet, residual: TanhNet, na: int, nb: int, metadata: dict | None = None) -> None:
        if na < 1 or nb < na + 1:
            raise ValueError(f"need na >= 1 and nb >= na + 1, got na={na}, nb={nb}")
        if (static.n_in, static.n_out) != (3, 2):
            raise ValueError("the inner static net must map 3 -> 2")
        n_in = 2 * na + 3 + 3 * (nb - 1)
        if (residual.n_in, residual.n_out) != (n_in, 2):
            raise ValueError(
                f"residual net must map {n_in} -> 2 for na={na}, nb={nb}, got {residual.n_in} -> {residual.n_out}"
            )
        self.static, self.residual, self.na, self.nb = static, residual, int(na), int(nb)
        self.metadata = dict(metadata or {})

    # -------------------------------------------------------------------- features
    def _check(self, y_hist: np.ndarray, u_hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.asarray(y_hist, dtype=float)
        u = np.asarray(u_hist, dtype=float)
        if y.shape != (self.na, 2):
            raise ValueError(f"y_hist must have shape ({self.na}, 2) (newest last), got {y.shape}")
        if u.shape != (self.nb, 3):
            raise ValueError(f"u_hist must have shape ({self.nb}, 3) (newest last), got {u.shape}")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
            raise ValueError("y_hist and u_hist must be finite")
        return y, u

    def _features(self, y: np.ndarray, u: np.ndarray, s_hist: np.ndarray) -> np.ndarray:
        r = y - s_hist  # residuals at the instants of y_hist
        du = np.diff(u, axis=0)
        return np.concatenate([r.ravel(), u[-1], du.ravel()])

    def step(self, y_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """y_{k+1} (m), shape (2,), from y_hist (na, 2) and u_hist (nb, 3), newest last."""
        y, u = self._check(y_hist, u_hist)
        s_all = self.static(u[-self.na - 1 :])  # s(u_{k-na+1}) .. s(u_{k+1})
        return s_all[-1] + self.residual(self._features(y, u, s_all[:-1]))

    def jacobians(self, y_hist: np.ndarray, u_hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d y_{k+1} / d y_hist.ravel() (2, 2 na) and d y_{k+1} / d u_hist.ravel() (2, 3 nb)."""
        y, u = self._check(y_hist, u_hist)
        na, nb = self.na, self.nb
        s_vals, s_jacs = zip(*(self.static.value_and_jacobian(x) for x in u[-na - 1 :]), strict=True)
        s_vals = np.array(s_vals)
        _, g_jac = self.residual.value_and_jacobian(self._features(y, u, s_vals[:-1]))
        g_r, g_u = g_jac[:, : 2 * na], g_jac[:, 2 * na : 2 * na + 3]
        g_du = g_jac[:, 2 * na + 3 :]
        jy = g_r.copy()
        ju = np.zeros((2, 3 * nb))
        # du_j = u_j - u_{j-1}: row j of diff(u) adds +1 on u[j+1] and -1 on u[j]
        for j in range(nb - 1):
            blk = g_du[:, 3 * j : 3 * j + 3]
            ju[:, 3 * (j + 1) : 3 * (j + 2)] += blk
            ju[:, 3 * j : 3 * (j + 1)] -= blk
        ju[:, 3 * (nb - 1) :] += g_u + s_jacs[-1]
        # r_i = y_i - s(u_i) for the na residuals, whose u sit at u_hist[nb-na-1 .. nb-2]
        for i in range(na):
            col = nb - na - 1 + i
            ju[:, 3 * col : 3 * col + 3] -= g_r[:, 2 * i : 2 * i + 2] @ s_jacs[i]
        return jy, ju

    def simulate(self, y0_hist: np.ndarray, u_seq: np.ndarray, u0_hist: np.ndarray | None = None) -> np.ndarray:
        """Free run (the model fed its own outputs): y_1..y_N (N, 2) in m.

        Args:
            y0_hist: (na, 2) measured outputs up to y_0, newest last.
            u_seq: (N, 3) pulley angles u_1..u_N, one per step to simulate.
            u0_hist: (nb - 1, 3) pulley angles up to u_0, newest last; default: u_seq[0] repeated
                (the arm at rest before the sequence).
        """
        y = np.array(y0_hist, dtype=float)
        u_seq = np.atleast_2d(_as_inputs(u_seq, 3, "u_seq")[0])
        if u0_hist is None:
            u0_hist = np.repeat(u_seq[:1], self.nb - 1, axis=0)
        u_all = np.vstack([np.asarray(u0_hist, dtype=float).reshape(self.nb - 1, 3), u_seq])
        s_all = self.static(u_all)
        r = y - s_all[self.nb - 1 - self.na : self.nb - 1] if y.shape == (self.na, 2) else None
        if r is None:
            raise ValueError(f"y0_hist must have shape ({self.na}, 2), got {y.shape}")
        out = np.empty((len(u_seq), 2))
        g = self.residual
        for k in range(len(u_seq)):
            uh = u_all[k : k + self.nb]
            r_next = g(np.concatenate([r.ravel(), uh[-1], np.diff(uh, axis=0).ravel()]))
            out[k] = s_all[k + self.nb - 1] + r_next
            r = np.vstack([r[1:], r_next])
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        return {**self.static.state_dict("static."), **self.residual.state_dict("residual.")}

    def architecture(self) -> dict[str, Any]:
        return {
            "type": "narx-residual: y[k+1] = s(u[k+1]) + g(r[k-na+1..k], u[k+1], du[k-nb+3..k+1])",
            "na": self.na,
            "nb": self.nb,
            "static_hidden": self.static.hidden,
            "residual_n_in": self.residual.n_in,
            "residual_hidden": self.residual.hidden,
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> DynamicSurrogate:
        arch = metadata["architecture"]
        na, nb = int(arch["na"]), int(arch["nb"])
        static = TanhNet.from_state_dict(sd, "static.", (3, int(arch["static_hidden"]), 2))
        n_in = 2 * na + 3 + 3 * (nb - 1)
        residual = TanhNet.from_state_dict(sd, "residual.", (n_in, int(arch["residual_hidden"]), 2))
        return cls(static, residual, na, nb, metadata)


# ---------------------------------------------------------------------------------------- deadband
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
        # written for speed (the NN-MPC runs it Np times a step): preallocated blocks, no stacking
        phi, w = x[:3], x[3:]
        z = np.empty(9)
        z[:3] = _DIFF @ phi
        z[3:6] = w
        z[6:] = u - phi
        a = np.tanh(self._w1 @ z + self._c1)
        w_f = w + self._w2 @ a + self._c2
        phi_f = phi + self.dt * w_f
        half = self.backlash / 2
        lo, hi = u - half, u + half
        phi_p = np.minimum(np.maximum(phi_f, lo), hi)
        q_p = _DIFF @ phi_p
        lim = self.joint_limit
        phi_n = np.cumsum(np.minimum(np.maximum(q_p, -lim), lim))
        x_n = np.empty(6)
        x_n[:3] = phi_n
        x_n[3:] = (phi_n - phi) / self.dt
        if not jac:
            return x_n, None, None
        dt = self.dt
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
        return x, _as_inputs(u, 3, "u")[0].reshape(3)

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
        u_seq = np.atleast_2d(_as_inputs(u_seq, 3, "u_seq")[0])
        xs = np.empty((len(u_seq), 6))
        for k, u in enumerate(u_seq):
            x = self._step(x, u, jac=False)[0]
            xs[k] = x
        return xs if states else self.output(xs)

    def linearise(self, x0: np.ndarray, u_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Free run from x0 along u_1..u_N (N, 3) and its sensitivity: y_1..y_N (N, 2) and
        d y_k / d u_j (N, 2, N, 3), zero for j > k, as an MPC linearises along its horizon."""
        x = self._check(x0, np.zeros(3))[0]
        u_seq = np.atleast_2d(_as_inputs(u_seq, 3, "u_seq")[0])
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
            c_mat = np.vstack([-ll * np.sin(phi), ll * np.cos(phi)])
            ys[k] = ll + ll * np.cos(phi).sum(), ll * np.sin(phi).sum()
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


from agents.surrogates.chain import ChainSurrogate  # noqa: E402  (it needs nothing of this module)

Surrogate = StaticSurrogate | DynamicSurrogate | DeadbandSurrogate | ChainSurrogate
"""A surrogate of any kind, as ``load_surrogate`` returns it."""
_CLASSES: dict[str, type] = {
    "static": StaticSurrogate,
    "dynamic": DynamicSurrogate,
    "deadband": DeadbandSurrogate,
    "chain": ChainSurrogate,
}


# ---------------------------------------------------------------------------------------- files
def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix in (".pt", ".json"):
        p = p.with_suffix("")
    return p.with_suffix(".pt"), p.with_suffix(".json")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_surrogate(model: Surrogate, path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``model`` as ``<path>.pt`` (torch state_dict, float64) and ``<path>.json``.

    ``metadata`` must hold ``arm_params`` (the ArmParams dict the model was fitted on); anything
    else in it (metrics, dataset, seed, git revision) is stored as given. The JSON adds the format,
    kind, architecture, signal definitions and the SHA-256 of the ``.pt``.
    """
    import torch

    if not isinstance(model, tuple(_CLASSES.values())):
        raise ValueError(f"model must be one of {sorted(_CLASSES)} surrogates, got {type(model).__name__}")
    if "arm_params" not in metadata:
        raise ValueError("metadata must hold 'arm_params' (the ArmParams dict the model was fitted on)")
    ArmParams.from_any(metadata["arm_params"])  # validates the field names and values
    pt, js = _paths(path)
    pt.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: torch.as_tensor(np.ascontiguousarray(v), dtype=torch.float64) for k, v in model.state_dict().items()}
    torch.save(sd, pt)
    meta = {
        **metadata,
        "format": FORMAT,
        "kind": model.kind,
        "architecture": model.architecture(),
        "signals": SIGNALS,
        "state_dict_file": pt.name,
        "state_dict_sha256": _sha256(pt),
    }
    js.write_text(json.dumps(meta, indent=1, default=_json_default) + "\n")
    model.metadata = meta


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def load_surrogate(
    path: str | Path | None = None, kind: str | None = "static", params: ArmParams | None = None
) -> Surrogate:
    """Load a surrogate saved by ``save_surrogate``; None loads the shipped default of ``kind``.
    ``kind`` None takes the kind the file's metadata states (the shipped static one without a path).

    Raises FileNotFoundError for a missing ``.pt`` or ``.json`` and ValueError for a corrupt or
    mismatched file (bad JSON, other format or kind, a ``.pt`` whose hash or tensors do not match
    the metadata), each naming the file. If ``params`` differ from the ArmParams the model was
    fitted on, warns (``UserWarning``) naming the differing fields.
    """
    if kind is not None and kind not in _CLASSES:
        raise ValueError(f"kind must be one of {sorted(_CLASSES)} or None, got {kind!r}")
    pt, js = _paths(DEFAULT_FILES[kind or "static"] if path is None else path)
    for f in (js, pt):
        if not f.is_file():
            raise FileNotFoundError(f"surrogate file {f} does not exist")
    try:
        meta = json.loads(js.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"surrogate metadata {js} is not valid JSON: {e}") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"surrogate metadata {js} has format {got!r}, expected {FORMAT!r}")
    if kind is None and meta.get("kind") in _CLASSES:
        kind = meta["kind"]
    if meta.get("kind") != kind:
        raise ValueError(f"surrogate {js} is a {meta.get('kind')!r} model, but kind={kind!r} was asked for")
    for key in ("architecture", "arm_params", "state_dict_sha256"):
        if key not in meta:
            raise ValueError(f"surrogate metadata {js} lacks {key!r}")
    if _sha256(pt) != meta["state_dict_sha256"]:
        raise ValueError(f"surrogate weights {pt} do not match their metadata {js.name} (SHA-256 differs)")
    import torch

    try:
        sd = torch.load(pt, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a corrupt archive
        raise ValueError(f"surrogate weights {pt} cannot be read: {e}") from e
    if not isinstance(sd, Mapping):
        raise ValueError(f"surrogate weights {pt} are not a state_dict")
    try:
        arrays = {k: v.detach().cpu().numpy() for k, v in sd.items()}
        model = _CLASSES[kind].from_state_dict(arrays, meta)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"surrogate weights {pt} do not fit the architecture in {js.name}: {e}") from e
    try:
        fitted = ArmParams.from_any(meta["arm_params"])
    except ValueError as e:
        raise ValueError(f"surrogate metadata {js} has invalid arm_params: {e}") from e
    if params is not None:
        check_params(fitted, ArmParams.from_any(params), str(js))
    return model


def fitted_params(surrogate: Any) -> ArmParams | None:
    """The ArmParams a surrogate was fitted on (its metadata), or None when it does not say."""
    meta = getattr(surrogate, "metadata", None)
    if not isinstance(meta, dict) or "arm_params" not in meta:
        return None
    return ArmParams.from_any(meta["arm_params"])


def check_params(fitted: ArmParams, used: ArmParams, where: str) -> list[str]:
    """Warn when ``used`` differs from the ArmParams a surrogate was ``fitted`` on; the differing
    field names are returned and named in the warning."""
    a, b = fitted.to_dict(), used.to_dict()
    diff = [k for k in a if not math.isclose(float(a[k]), float(b[k]), rel_tol=1e-12, abs_tol=0.0)]
    if diff:
        detail = ", ".join(f"{k}: fitted {a[k]!r}, plant {b[k]!r}" for k in diff)
        warnings.warn(f"surrogate {where} was fitted on other ArmParams than the plant ({detail})", stacklevel=3)
    return diff
