"""The tasks' envs: the paper's rhombus and circle, and any reference (``cdra_gym.tasks`` names
them; each fixes CDRAEnv's reference)."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cdra_gym.envs import references as refs
from cdra_gym.envs._docs import DOC_COMMON, DOC_HISTORY
from cdra_gym.envs.cdra_env import CDRAEnv
from cdra_gym.envs.randomize import box_corners
from cdra_gym.physics import ArmParams

__all__ = ["FAMILIES", "CircleEnv", "RhombusEnv", "TrackEnv"]

FAMILIES = ("random", "shapes", "mixed")
"""TrackEnv's reference families: random curves, random shapes of the paper's kind, or either at even odds."""


class _PaperPathEnv(CDRAEnv):
    """CDRAEnv on one of the paper's paths, drawn at the env's control step."""

    path: Callable[[float], np.ndarray]
    """The path's reference at a control step (s): ``references.rhombus``, ``references.circle``."""

    def __init__(self, **kwargs: Any) -> None:
        params = ArmParams.from_any(kwargs.pop("params", None))
        super().__init__(reference=type(self).path(params.control_dt), params=params, **kwargs)


class RhombusEnv(_PaperPathEnv):
    __doc__ = (
        """The paper's rhombus (section 3.1): CDRA-Rhombus-v0.

    ## Description

    From rest at (1.6, 0) through (1.4, 0.4), (1.2, 0), (1.4, -0.4) back to (1.6, 0) m, at constant
    speed along each side, in 20 s (4000 steps). See CDRAEnv for the arm.

    >>> import gymnasium as gym, cdra_gym
    >>> env = gym.make("CDRA-Rhombus-v0")
    >>> obs, info = env.reset(seed=0)
    >>> info["ee_pos"].round(3).tolist(), env.unwrapped.reference.shape
    ([1.6, 0.0], (4001, 2))
"""
        + DOC_COMMON
        + DOC_HISTORY
    )

    path = staticmethod(refs.rhombus)


class CircleEnv(_PaperPathEnv):
    __doc__ = (
        """The paper's circle (section 3.2): CDRA-Circle-v0.

    ## Description

    Radius 0.15 m about (1.45, 0), one counter-clockwise turn from (1.6, 0) in 20 s (4000 steps).
    See CDRAEnv for the arm.

    >>> import gymnasium as gym, cdra_gym
    >>> env = gym.make("CDRA-Circle-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((41,), (3,))
"""
        + DOC_COMMON
        + DOC_HISTORY
    )

    path = staticmethod(refs.circle)


class TrackEnv(CDRAEnv):
    __doc__ = (
        """Any reference: CDRA-Track-v0.

    ## Description

    ``reference`` takes an (N, 2) array of end-effector targets in m, one per control step (a wrong
    shape or non-finite values raise ``ValueError``; any point outside the workspace raises it at
    reset, naming the point). Without it, every reset draws a reference of ``duration`` seconds
    (at least one control step) from ``np_random``, for training policies that generalise, of
    the ``family`` chosen: ``"random"``, a smooth random curve
    (``cdra_gym.envs.references.random_reference``); ``"shapes"``, a random polygon or ellipse of the
    paper's kind from its start point (``random_shape``; never the paper's own); ``"mixed"``, either,
    at even odds on each reset. Extra arguments beyond CDRAEnv's: ``reference`` (None),
    ``duration`` (10.0 s), ``amplitude`` (0.6: the random curve's joint angles stay within
    amplitude * joint_limit; 1.0 covers the whole workspace, the paper tasks' corners included; up
    to 2.0, clipped at the joint limits, so that the reference dwells on the workspace boundary;
    shapes do not use it) and ``family`` ("random").

    >>> import gymnasium as gym, cdra_gym
    >>> env = gym.make("CDRA-Track-v0")
    >>> _, info = env.reset(seed=1)
    >>> env.unwrapped.reference.shape
    (2001, 2)
"""
        + DOC_COMMON.replace(
            "    | params | None |",
            "    | reference | None | (N, 2) targets in m; None draws a random one on each reset |\n"
            "    | duration | 10.0 | length of a random reference, in s |\n"
            "    | amplitude | 0.6 | bound of a random reference's joint angles, as a fraction of joint_limit (at most 2; "
            "above 1 clipped at the limits) |\n"
            '    | family | "random" | random references: "random" curves, "shapes" of the paper\'s kind, or "mixed" |\n'
            "    | params | None |",
        )
        + DOC_HISTORY
    )

    def __init__(
        self,
        reference: np.ndarray | None = None,
        duration: float = 10.0,
        amplitude: float = 0.6,
        family: str = "random",
        **kwargs: Any,
    ) -> None:
        if family not in FAMILIES:
            raise ValueError(f"family must be one of {', '.join(map(repr, FAMILIES))}, got {family!r}")
        if not math.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration must be > 0 s, got {duration!r}")
        if not math.isfinite(amplitude) or not 0 < amplitude <= refs.MAX_AMPLITUDE:
            raise ValueError(f"amplitude must be in (0, {refs.MAX_AMPLITUDE:g}], got {amplitude!r}")
        self.duration = float(duration)
        self.amplitude = float(amplitude)
        self.family = family
        super().__init__(reference=reference, **kwargs)
        if reference is None and refs.n_points(self.duration, self.base_params.control_dt) < 2:
            raise ValueError(
                f"duration must last at least one control step ({self.base_params.control_dt:g} s), got {duration!r}"
            )
        if reference is None and family != "random":
            # every arm a reset can draw must fit the shapes: a clear error now, not at some reset
            for geometry in sorted(
                {(c.link_length, c.joint_limit) for c in box_corners(self.base_params, self.randomize)}
            ):
                problem = _shapes_problem(*geometry)
                if problem:
                    raise ValueError(f"family {family!r}: {problem}")

    def _make_reference(self, rng: np.random.Generator) -> np.ndarray:
        if self._fixed_reference is not None:
            return super()._make_reference(rng)
        family = self.family
        if family == "mixed":
            family = FAMILIES[int(rng.integers(2))]
        if family == "shapes":
            self._random_q0 = np.zeros(3)  # a shape starts at the stretched arm's point
            return refs.random_shape(rng, self.params, duration=self.duration)
        ref, q = refs.random_reference(
            rng, self.params, duration=self.duration, amplitude=self.amplitude, return_joint_angles=True
        )
        self._random_q0 = q[0]
        return ref

    def _start_joint_angles(self) -> np.ndarray:
        # A random reference starts from the pose it was drawn from (near the joint limits the
        # inverse kinematics may not find that pose, and the pose sets the starting branch).
        if self._fixed_reference is None:
            return self._random_q0.copy()
        return super()._start_joint_angles()


@functools.lru_cache(maxsize=64)
def _shapes_problem(link_length: float, joint_limit: float) -> str | None:
    """Why random shapes cannot be drawn for an arm of this geometry (None: they can)."""
    params = ArmParams(link_length=link_length, joint_limit=joint_limit)
    try:
        refs.random_shape(np.random.default_rng(0), params, duration=1.0)
    except ValueError as exc:
        return f"{exc} for link_length {link_length:g} m and joint_limit {joint_limit:g} rad"
    return None
