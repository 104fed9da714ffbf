"""pygame drawing of the arm: links, joints, pulleys, cables, the reference and the trace.

"rgb_array" draws on an off-screen surface (works headless); "human" opens a window.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np

from cdra_gym.physics import ArmParams, pulley_positions

if TYPE_CHECKING:
    from cdra_gym.envs.cdra_env import CDRAEnv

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


class Renderer:
    """Draws a CDRAEnv; one per env."""

    def __init__(self, params: ArmParams, render_mode: str, fps: int) -> None:
        try:
            import pygame
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError("rendering needs pygame: pip install 'cdra-gym[render]'") from exc
        self.pygame = pygame
        self.params = params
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
        x = (xy[0] - X_RANGE[0]) * self.scale
        y = (Y_RANGE[1] - xy[1]) * self.scale
        return int(round(x)), int(round(y))

    def draw(self, env: CDRAEnv) -> np.ndarray | None:
        pg = self.pygame
        p = env.params
        surf = self.surface
        surf.fill(BACKGROUND)
        px = self.to_px

        # reference path and current target
        if len(env.reference) > 1:
            pg.draw.lines(surf, REFERENCE, False, [px(r) for r in env.reference[::5]], 2)
        pg.draw.circle(surf, TARGET, px(env.ref_pos), 5)

        # base link D
        width = max(2, int(p.link_width * self.scale))
        pg.draw.line(surf, BASE, px((0.0, 0.0)), px((p.link_length, 0.0)), width)

        state = env.sim.state()
        pts = env.sim.pivot_positions()  # as the bodies carry them
        joints = [np.array([p.link_length, 0.0])] + [pts[i, 1] for i in range(3)]

        # moving links and joints
        for i in range(3):
            pg.draw.line(surf, LINK, px(pts[i, 0]), px(pts[i, 1]), width)
        for j in joints[:3]:
            pg.draw.circle(surf, JOINT, px(j), max(3, width // 3))

        # pulleys and cables, drawn over the links: pulley -> base pivot -> along the links (offset
        # to one side so that the three stay apart) -> the middle of link i, where it ends.
        # Orange: engaged (at a deadband edge); pale: slack.
        cable_w = max(1, int(2 * p.cable_radius * self.scale))
        for i, centre in enumerate(pulley_positions(p)):
            r = p.pulley_radius * self.scale
            angle = state.pulley_angles[i]
            pg.draw.circle(surf, PULLEY, px(centre), int(r), 3)
            tip = centre + p.pulley_radius * np.array([math.cos(angle), math.sin(angle)])
            pg.draw.line(surf, PULLEY, px(centre), px(tip), 3)
            deflection = state.pulley_angles[i] - state.link_angles[i]
            engaged = abs(deflection) >= p.backlash / 2 - 1e-6
            offset = (i - 1) * 0.012
            path = [centre + np.array([0.0, p.pulley_radius])]
            for k in range(i + 1):
                a, b = pts[k, 0], (pts[k, 1] if k < i else 0.5 * (pts[k, 0] + pts[k, 1]))
                n = np.array([-(b - a)[1], (b - a)[0]])
                n = n / (np.linalg.norm(n) + 1e-12) * offset
                path += [a + n, b + n]
            pg.draw.lines(surf, CABLE if engaged else SLACK, False, [px(v) for v in path], cable_w)

        # end-effector trace
        if len(env._trace) > 1:
            pg.draw.lines(surf, TRACE, False, [px(v) for v in env._trace[-4000:]], 2)
        pg.draw.circle(surf, TRACE, px(state.ee_pos), 4)
        if self.font is not None:
            err = np.linalg.norm(env.ref_pos - state.ee_pos) * 1e3
            text = f"t = {state.time:5.2f} s   error = {err:6.1f} mm"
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
