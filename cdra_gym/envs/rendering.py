"""pygame drawing of the arm: links, joints, pulleys, cables, the reference and the trace.

The renderer draws a ``Frame``, plain arrays of one instant (what an env's ``info`` holds, the
reference and the end-effector trace), so a recorded episode draws without its env:

>>> import gymnasium as gym, cdra_gym
>>> from cdra_gym.envs.rendering import Frame, Renderer
>>> env = gym.make("CDRA-Circle-v0")
>>> _, info = env.reset(seed=0)
>>> infos = [info] + [env.step([0.5, 0.0, -0.5])[4] for _ in range(3)]
>>> params, reference = env.unwrapped.params, env.unwrapped.reference
>>> env.close()
>>> trace = [i["ee_pos"] for i in infos]
>>> renderer = Renderer("rgb_array")
>>> pictures = [renderer.draw(Frame.from_info(i, params, reference, trace[: k + 1]), params) for k, i in enumerate(infos)]
>>> pictures[-1].shape, pictures[-1].dtype
((640, 640, 3), dtype('uint8'))

"rgb_array" draws on an off-screen surface (works headless); "human" opens a window.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cdra_gym.physics import ArmParams, joint_positions, pulley_positions

SIZE = 640
# World window, in m: room for the arm at its limits and the pulleys left of the base.
X_RANGE = (-0.45, 1.85)
Y_RANGE = (-1.15, 1.15)

BACKGROUND = (250, 250, 247)
LINK = (70, 90, 120)
BASE = (40, 40, 40)
JOINT = (20, 20, 20)
PULLEY = (150, 110, 60)
CABLE = (200, 120, 30)
SLACK = (210, 190, 150)
REFERENCE = (150, 150, 150)
TRACE = (210, 40, 40)
TARGET = (30, 150, 60)
TRACE_POINTS = 4000  # the trace drawn: the last 20 s of the end effector at the default control step


@dataclass(frozen=True)
class Frame:
    """What one picture shows, as plain arrays (m, rad, s)."""

    joints: np.ndarray
    """The base, the pivots of C, B, A and the end effector, shape (5, 2) (``joint_positions``)."""
    link_angles: np.ndarray
    """Absolute angles of links C, B, A, shape (3,)."""
    pulley_angles: np.ndarray
    """Pulley angles C, B, A, shape (3,)."""
    ee_pos: np.ndarray
    """The end effector, shape (2,)."""
    target: np.ndarray
    """The current reference point, shape (2,)."""
    reference: np.ndarray
    """The whole reference path, shape (N, 2)."""
    trace: np.ndarray
    """The end effector's path so far, shape (M, 2)."""
    time: float
    """Simulated time, in s."""

    @classmethod
    def from_info(
        cls, info: Mapping[str, Any], params: ArmParams, reference: np.ndarray, trace: Sequence[np.ndarray]
    ) -> Frame:
        """The frame of an env's ``info`` (its joint_angles, link_angles, pulley_angles, ee_pos,
        ref_pos and time), the episode's ``params``, the reference and the end-effector trace."""
        return cls(
            joints=joint_positions(np.asarray(info["joint_angles"]), params),
            link_angles=np.asarray(info["link_angles"], dtype=float),
            pulley_angles=np.asarray(info["pulley_angles"], dtype=float),
            ee_pos=np.asarray(info["ee_pos"], dtype=float),
            target=np.asarray(info["ref_pos"], dtype=float),
            reference=np.asarray(reference, dtype=float).reshape(-1, 2),
            trace=np.asarray(trace, dtype=float).reshape(-1, 2),
            time=float(info["time"]),
        )


class Renderer:
    """Draws Frames on one surface (one per env, or one per recorded episode)."""

    def __init__(self, render_mode: str = "rgb_array", fps: int = 200) -> None:
        try:
            import pygame
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError("rendering needs pygame: pip install 'cdra-gym[render]'") from exc
        self.pygame = pygame
        self.mode = render_mode
        self.fps = fps
        self.scale = SIZE / (X_RANGE[1] - X_RANGE[0])
        if render_mode == "human":
            pygame.display.init()
            self.window = pygame.display.set_mode((SIZE, SIZE))
            pygame.display.set_caption("cdra-gym")
            self.clock = pygame.time.Clock()
        else:
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            self.window = None
            self.clock = None
        self.surface = pygame.Surface((SIZE, SIZE))
        try:
            pygame.font.init()
            self.font = pygame.font.Font(None, 24)
        except Exception:  # no font support in this pygame build: draw without the caption
            self.font = None

    def to_px(self, xy: np.ndarray) -> tuple[int, int]:
        """Pixel of a world point (m)."""
        x = (xy[0] - X_RANGE[0]) * self.scale
        y = (Y_RANGE[1] - xy[1]) * self.scale
        return int(round(x)), int(round(y))

    def draw(self, frame: Frame, params: ArmParams) -> np.ndarray | None:
        """Draw ``frame`` of an arm with ``params``: the picture as an (H, W, 3) uint8 array in
        "rgb_array" mode, None in "human" mode (shown in the window)."""
        pg = self.pygame
        p = params
        surf = self.surface
        surf.fill(BACKGROUND)
        px = self.to_px

        # reference path and current target
        if len(frame.reference) > 1:
            pg.draw.lines(surf, REFERENCE, False, [px(r) for r in frame.reference[::5]], 2)
        pg.draw.circle(surf, TARGET, px(frame.target), 5)

        # base link D
        width = max(2, int(p.link_width * self.scale))
        joints = frame.joints
        pg.draw.line(surf, BASE, px(joints[0]), px(joints[1]), width)

        # moving links and joints
        for i in range(1, 4):
            pg.draw.line(surf, LINK, px(joints[i]), px(joints[i + 1]), width)
        for j in joints[1:4]:
            pg.draw.circle(surf, JOINT, px(j), max(3, width // 3))

        # pulleys and cables, drawn over the links: pulley -> base pivot -> along the links (offset
        # to one side so that the three stay apart) -> the middle of link i, where it ends.
        # Orange: engaged (at a deadband edge); pale: slack.
        cable_w = max(1, int(2 * p.cable_radius * self.scale))
        for i, centre in enumerate(pulley_positions(p)):
            r = p.pulley_radius * self.scale
            angle = frame.pulley_angles[i]
            pg.draw.circle(surf, PULLEY, px(centre), int(r), 3)
            tip = centre + p.pulley_radius * np.array([math.cos(angle), math.sin(angle)])
            pg.draw.line(surf, PULLEY, px(centre), px(tip), 3)
            deflection = frame.pulley_angles[i] - frame.link_angles[i]
            engaged = abs(deflection) >= p.backlash / 2 - 1e-6
            offset = (i - 1) * 0.012
            path = [centre + np.array([0.0, p.pulley_radius])]
            for k in range(i + 1):
                a, b = joints[k + 1], (joints[k + 2] if k < i else 0.5 * (joints[k + 1] + joints[k + 2]))
                n = np.array([-(b - a)[1], (b - a)[0]])
                n = n / (np.linalg.norm(n) + 1e-12) * offset
                path += [a + n, b + n]
            pg.draw.lines(surf, CABLE if engaged else SLACK, False, [px(v) for v in path], cable_w)

        # end-effector trace
        if len(frame.trace) > 1:
            pg.draw.lines(surf, TRACE, False, [px(v) for v in frame.trace[-TRACE_POINTS:]], 2)
        pg.draw.circle(surf, TRACE, px(frame.ee_pos), 4)
        if self.font is not None:
            err = np.linalg.norm(frame.target - frame.ee_pos) * 1e3
            text = f"t = {frame.time:5.2f} s   error = {err:6.1f} mm"
            surf.blit(self.font.render(text, True, JOINT), (10, 10))

        if self.mode == "human":
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(pg.surfarray.array3d(surf), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
