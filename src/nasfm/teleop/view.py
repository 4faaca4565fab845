"""The live top-down view of teleoperation (pygame), following the companion."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402  (after the prompt is hidden)

from ..config import FeatureParams, SimParams  # noqa: E402
from ..sim.state import Contact, WorldBatch  # noqa: E402
from ..world.geometry import BOX, CYLINDER, SPHERE  # noqa: E402
from ..world.metric import MetricParams, proxemic_score  # noqa: E402
from ..world.spec import EnvSpec  # noqa: E402
from .devices import PREDICTION_HORIZON, Command

# ----------------------------------------------------------------------------- view

_FLOOR = (236, 236, 230)
_GRID = (218, 218, 210)
_GRID_5 = (200, 200, 192)
_INK = (30, 30, 30)
_BLOCK = (90, 90, 95)  # obstacle at the drone's height
_BLOCK_CLEAR = (185, 185, 190)  # obstacle above or below the drone
_TRUNK = (120, 82, 50)
_CANOPY = (60, 140, 60)
_GOAL = (44, 160, 44)
_COMPANION = (31, 119, 180)
_BOT = (255, 127, 14)
_PREDICTION = (220, 20, 20)
_DRONE = (40, 40, 40)
_ZONE_B = (44, 160, 44, 55)
_ZONE_C = (214, 39, 40, 60)
_PANEL = (250, 250, 248)
_HEIGHT_FILL = (120, 160, 220)


class TeleopView:
    """A live top-down view of one environment (pygame window, or any surface).

    Drawn each frame: the floor with a 1 m grid; the bounds; obstacle footprints (walls as
    rotated rectangles, trunks and canopies as circles; dark where they reach the drone's
    height, light where it passes over or under them); the goals (unless
    ``companion.goals_hidden``); the proxemic zones B (green) and C (red) cut at the drone's
    height; the bots; the companion; its predicted position ``PREDICTION_HORIZON`` s ahead
    (position + velocity · 1 s) as a red circle on the floor; the drone with its velocity; a
    height bar; the time and the metric; a dashed line from the companion to its current
    goal (also when the goal lies off screen); a scale bar; a legend (:data:`LEGEND`). The
    camera is centred between the companion and the drone, and zooms out when they are too
    far apart to fit.
    """

    #: What the marks mean, as the legend shows them: (colour, text).
    LEGEND: tuple[tuple[tuple[int, ...], str], ...] = (
        (_COMPANION, "companion"),
        (_BOT, "pedestrian"),
        (_PREDICTION, "red dot: companion in 1 s (predicted)"),
        (_ZONE_B[:3], "green ring: zone B, scored 1 (d_B)"),
        (_ZONE_C[:3], "red ring: zone C, too close (d_C)"),
        (_GOAL, "goal (filled: the current one)"),
        (_DRONE, "drone, arrow: velocity"),
    )

    def __init__(
        self,
        spec: EnvSpec,
        size: tuple[int, int] = (1000, 720),
        pixels_per_metre: float = 48.0,
        surface: pygame.Surface | None = None,
        sim_params: SimParams | None = None,
        metric_params: MetricParams | None = None,
    ) -> None:
        """Open the window (or take a surface to draw on).

        Args:
            spec: the environment (for what the world arrays do not hold: goals_hidden).
            size: window size, px (ignored with ``surface``).
            pixels_per_metre: the scale while companion and drone fit at it.
            surface: draw here instead of opening a window.
            sim_params: the drone's collision radius and the goals' radius.
            metric_params: zone radii drawn around the companion.
        """
        if surface is None:
            pygame.display.init()
            surface = pygame.display.set_mode(size)
            pygame.display.set_caption(f"NASFM teleop · {spec.env_type}")
        pygame.font.init()
        self.spec = spec
        self.surface = surface
        self.pixels_per_metre = float(pixels_per_metre)
        self.sim_params = sim_params or SimParams()
        self.metric_params = metric_params or MetricParams()
        self.centre_height = FeatureParams().centre_height  # m, the metric's point
        self.font = pygame.font.Font(None, 24)
        self.small = pygame.font.Font(None, 19)
        self.panel_width = 90
        self.hint = "arrows / WASD move · R / F up, down · space brake · Esc end"
        self._overlay = pygame.Surface(surface.get_size(), pygame.SRCALPHA)
        self.centre = np.zeros(2)  # camera centre, m
        self.scale = self.pixels_per_metre  # px / m

    # --- camera

    @property
    def map_size(self) -> tuple[int, int]:
        """Width and height of the map area (left of the height panel), px."""
        w, h = self.surface.get_size()
        return w - self.panel_width, h

    def follow(self, world: WorldBatch) -> None:
        """Centre the camera between the companion and the drone; zoom out to fit both."""
        comp = world.companion_pos[0]
        drone = world.drone_pos[0, :2]
        self.centre = 0.5 * (comp + drone)
        w, h = self.map_size
        need = 0.5 * float(np.max(np.abs(comp - drone) * [1.0, w / h])) + 3.0  # m, half-width
        self.scale = min(self.pixels_per_metre, 0.5 * w / need)

    def to_screen(self, xy: Sequence[float] | np.ndarray) -> tuple[int, int]:
        """World (x, y) in m -> pixel (column, row) of the map."""
        w, h = self.map_size
        col = w / 2 + (float(xy[0]) - self.centre[0]) * self.scale
        row = h / 2 - (float(xy[1]) - self.centre[1]) * self.scale
        return round(col), round(row)

    def _px(self, metres: float) -> int:
        return max(1, round(metres * self.scale))

    # --- drawing

    def draw(
        self,
        world: WorldBatch,
        mean_metric: float | None = None,
        command: Command | None = None,
        flip: bool = True,
    ) -> None:
        """Draw one frame of environment 0 of ``world``.

        Args:
            world: the current state (B = 1).
            mean_metric: the episode's mean score so far, shown beside the frame's.
            command: the pilot's last command, shown as an arrow on the drone.
            flip: show the frame (``pygame.display.flip``) when drawing on the display.
        """
        self.follow(world)
        s = self.surface
        s.fill(_FLOOR)
        self._overlay.fill((0, 0, 0, 0))
        self._draw_grid()
        z = float(world.drone_pos[0, 2])
        self._draw_bounds(world)
        self._draw_goals(world)
        self._draw_obstacles(world, z)
        self._draw_zones(world, z)
        s.blit(self._overlay, (0, 0))
        self._draw_people(world)
        self._draw_drone(world, command)
        self._draw_hud(world, mean_metric)
        self._draw_scale()
        self._draw_legend()
        self._draw_height_bar(world)
        if flip and s is pygame.display.get_surface():
            pygame.display.flip()

    def _draw_grid(self) -> None:
        w, h = self.map_size
        half_w, half_h = w / 2 / self.scale, h / 2 / self.scale
        cx, cy = self.centre
        for x in range(math.floor(cx - half_w), math.ceil(cx + half_w) + 1):
            col = self.to_screen((x, cy))[0]
            pygame.draw.line(self.surface, _GRID_5 if x % 5 == 0 else _GRID, (col, 0), (col, h))
        for y in range(math.floor(cy - half_h), math.ceil(cy + half_h) + 1):
            row = self.to_screen((cx, y))[1]
            pygame.draw.line(self.surface, _GRID_5 if y % 5 == 0 else _GRID, (0, row), (w, row))

    def _draw_bounds(self, world: WorldBatch) -> None:
        if not world.solids.has_bounds[0]:
            return
        lo, hi = world.solids.bounds_lo[0], world.solids.bounds_hi[0]
        corners = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
        pygame.draw.polygon(self.surface, _INK, [self.to_screen(c) for c in corners], 2)

    def _draw_goal_direction(self, world: WorldBatch, current: int) -> None:
        """A dashed line from the companion toward its current goal (clipped to the map)."""
        if not (0 <= current < world.goals.shape[1] and world.goals_mask[0, current]):
            return
        start = np.asarray(world.companion_pos[0], dtype=float)
        vec = np.asarray(world.goals[0, current], dtype=float) - start
        length = float(np.linalg.norm(vec))
        if length < 1e-6:
            return
        step = 0.4  # m per dash and gap
        for k in range(int(min(length, 200.0) / step / 2)):
            a = start + vec / length * (2 * k * step)
            b = start + vec / length * ((2 * k + 1) * step)
            pygame.draw.line(self.surface, _GOAL, self.to_screen(a), self.to_screen(b), 2)

    def _draw_scale(self) -> None:
        """A scale bar of 1, 2, 5 or 10 m (whichever is 60-150 px) at the bottom left."""
        metres = next((m for m in (1, 2, 5, 10, 20, 50) if self._px(m) >= 60), 100)
        x0, y = 10, self.map_size[1] - 34
        x1 = x0 + self._px(metres)
        pygame.draw.line(self.surface, _INK, (x0, y), (x1, y), 3)
        for x in (x0, x1):
            pygame.draw.line(self.surface, _INK, (x, y - 5), (x, y + 5), 2)
        self.surface.blit(self.small.render(f"{metres} m", True, _INK), (x1 + 6, y - 7))

    def _draw_legend(self) -> None:
        """The legend (:data:`LEGEND`) in the bottom right corner of the map."""
        rows = [self.small.render(text, True, _INK) for _, text in self.LEGEND]
        w = max(r.get_width() for r in rows) + 30
        h = 18 * len(rows) + 8
        x0, y0 = self.map_size[0] - w - 6, self.map_size[1] - h - 28
        box = pygame.Surface((w, h))
        box.set_alpha(210)
        box.fill(_PANEL)
        self.surface.blit(box, (x0, y0))
        for i, ((colour, _), text) in enumerate(zip(self.LEGEND, rows, strict=True)):
            cy = y0 + 12 + 18 * i
            pygame.draw.circle(self.surface, colour, (x0 + 12, cy), 6)
            self.surface.blit(text, (x0 + 24, cy - 6))

    def _draw_goals(self, world: WorldBatch) -> None:
        if self.spec.companion.goals_hidden:
            return
        current = int(world.goal_index[0])
        self._draw_goal_direction(world, current)
        r = self.sim_params.people.goal_radius
        for g in np.flatnonzero(world.goals_mask[0]):
            at = self.to_screen(world.goals[0, g])
            if g < current:
                pygame.draw.circle(self.surface, _GOAL, at, self._px(r), 1)
            else:
                pygame.draw.circle(self.surface, _GOAL, at, self._px(r), 0 if g == current else 3)
            label = self.small.render(str(g + 1), True, _INK)
            self.surface.blit(label, (at[0] + self._px(r) + 2, at[1] - 8))

    def _draw_obstacles(self, world: WorldBatch, z: float) -> None:
        rc = self.sim_params.collision_radius
        solids = world.solids
        for row in solids.of(0, BOX):
            c, half, cos, sin = row[0:3], row[3:6], row[6], row[7]
            corners = []
            for u, v in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
                dx, dy = u * half[0], v * half[1]
                corners.append(self.to_screen((c[0] + cos * dx - sin * dy,
                                               c[1] + sin * dx + cos * dy)))  # fmt: skip
            hits = c[2] - half[2] - rc < z < c[2] + half[2] + rc
            pygame.draw.polygon(self.surface, _BLOCK if hits else _BLOCK_CLEAR, corners)
        for row in solids.of(0, CYLINDER):
            at = self.to_screen(row[0:2])
            hits = z < row[3] + rc
            colour = _TRUNK if hits else _BLOCK_CLEAR
            pygame.draw.circle(self.surface, colour, at, self._px(row[2]))
        for row in solids.of(0, SPHERE):
            c, r = row[0:3], float(row[3])
            at = self.to_screen(c[:2])
            pygame.draw.circle(self._overlay, (*_CANOPY, 70), at, self._px(r))
            pygame.draw.circle(self._overlay, (*_CANOPY, 160), at, self._px(r), 1)
            dz = z - float(c[2])
            if abs(dz) < r + rc:  # the slice the drone would touch, at its height
                slice_r = math.sqrt(max((r + rc) ** 2 - dz * dz, 0.0)) - rc
                if slice_r > 0:
                    pygame.draw.circle(self._overlay, (*_CANOPY, 200), at, self._px(slice_r))

    def _draw_zones(self, world: WorldBatch, z: float) -> None:
        """Zones B and C of the metric (balls round the companion's centre), cut at height z."""
        dz = z - self.centre_height
        at = self.to_screen(world.companion_pos[0])
        m = self.metric_params
        for radius, colour in ((m.d_b, _ZONE_B), (m.d_c, _ZONE_C)):
            if abs(dz) < radius:
                pygame.draw.circle(
                    self._overlay, colour, at, self._px(math.sqrt(radius**2 - dz**2))
                )

    def _arrow(self, start: np.ndarray, vec: np.ndarray, colour, width: int = 2) -> None:
        a, b = self.to_screen(start), self.to_screen(start + vec)
        if a != b:
            pygame.draw.line(self.surface, colour, a, b, width)

    def _draw_people(self, world: WorldBatch) -> None:
        mask = world.people_mask[0]
        pr = self._px(self.sim_params.people.radius)
        for i in np.flatnonzero(mask[1:]) + 1:
            at = self.to_screen(world.people_pos[0, i])
            pygame.draw.circle(self.surface, _BOT, at, pr)
            self._arrow(world.people_pos[0, i], world.people_vel[0, i] * 0.5, _INK, 1)
        comp, vel = world.companion_pos[0], world.companion_vel[0]
        predicted = comp + vel * PREDICTION_HORIZON
        pygame.draw.line(self.surface, _PREDICTION, self.to_screen(comp), self.to_screen(predicted))
        pygame.draw.circle(self.surface, _PREDICTION, self.to_screen(predicted), pr)
        pygame.draw.circle(self.surface, _COMPANION, self.to_screen(comp), pr)
        pygame.draw.circle(self.surface, _INK, self.to_screen(comp), pr, 1)

    def _draw_drone(self, world: WorldBatch, command: Command | None) -> None:
        pos, vel = world.drone_pos[0], world.drone_vel[0]
        centre = self.to_screen(pos[:2])
        arm = max(6, self._px(self.sim_params.collision_radius))
        touching = int(world.contact[0]) != 0
        colour = _PREDICTION if touching else _DRONE
        for dx, dy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            tip = (centre[0] + dx * arm, centre[1] + dy * arm)
            pygame.draw.line(self.surface, colour, centre, tip, 3)
            pygame.draw.circle(self.surface, colour, tip, max(3, arm // 2), 2)
        self._arrow(pos[:2], vel[:2] * PREDICTION_HORIZON, colour, 2)
        if command is not None and not command.brake:
            self._arrow(pos[:2], np.asarray(command.axes[:2]) * 0.6, (120, 60, 180), 3)
        label = self.small.render(f"{pos[2]:.1f} m", True, _INK)
        self.surface.blit(label, (centre[0] + arm + 6, centre[1] - arm - 14))

    def _draw_hud(self, world: WorldBatch, mean_metric: float | None) -> None:
        centre = np.array([*world.companion_pos[0], self.centre_height])
        score = float(proxemic_score(centre, world.drone_pos[0], self.metric_params))
        t = float(world.time[0])
        limit = float(world.max_steps[0]) * world.dt
        speed = float(np.linalg.norm(world.drone_vel[0]))
        lines = [f"t {t:6.1f} s / {limit:.0f} s", f"metric {score:.2f}"]
        if mean_metric is not None:
            lines[-1] += f"   mean {mean_metric:.2f}"
        lines.append(f"speed {speed:.1f} m/s   height {world.drone_pos[0, 2]:.2f} m")
        touched = [k.name.lower() for k in Contact if k and int(world.contact[0]) & k]
        if touched:
            lines.append("contact: " + ", ".join(touched))
        rendered = [
            self.font.render(text, True, _PREDICTION if text.startswith("contact") else _INK)
            for text in lines
        ]
        box = pygame.Surface((max(r.get_width() for r in rendered) + 16, 22 * len(lines) + 10))
        box.set_alpha(200)
        box.fill(_PANEL)
        self.surface.blit(box, (0, 0))
        for i, text in enumerate(rendered):
            self.surface.blit(text, (8, 8 + 22 * i))
        hint = self.small.render(self.hint, True, _INK)
        strip = pygame.Surface((hint.get_width() + 16, 22))
        strip.set_alpha(200)
        strip.fill(_PANEL)
        self.surface.blit(strip, (0, self.map_size[1] - 22))
        self.surface.blit(hint, (8, self.map_size[1] - 17))

    def _draw_height_bar(self, world: WorldBatch) -> None:
        w, h = self.surface.get_size()
        x0 = w - self.panel_width
        pygame.draw.rect(self.surface, _PANEL, (x0, 0, self.panel_width, h))
        pygame.draw.line(self.surface, _INK, (x0, 0), (x0, h))
        z = float(world.drone_pos[0, 2])
        solids = world.solids
        top = float(solids.bounds_hi[0, 2]) if solids.has_bounds[0] else max(4.0, math.ceil(z + 1))
        y_lo, y_hi = h - 40, 40
        bar_x = x0 + 22

        def row(height: float) -> int:
            return round(y_lo + (y_hi - y_lo) * min(max(height / top, 0.0), 1.0))

        pygame.draw.rect(self.surface, _GRID, (bar_x, y_hi, 16, y_lo - y_hi))
        pygame.draw.rect(self.surface, _HEIGHT_FILL, (bar_x, row(z), 16, y_lo - row(z)))
        for m in range(int(top) + 1):
            pygame.draw.line(self.surface, _INK, (bar_x - 4, row(m)), (bar_x, row(m)))
            self.surface.blit(self.small.render(str(m), True, _INK), (bar_x - 16, row(m) - 6))
        head = row(self.sim_params.people.height)
        pygame.draw.line(self.surface, _COMPANION, (bar_x, head), (bar_x + 16, head), 2)
        self.surface.blit(self.small.render("head", True, _COMPANION), (bar_x + 19, head - 6))
        tip = row(z)
        marker = [(bar_x + 17, tip), (bar_x + 27, tip - 6), (bar_x + 27, tip + 6)]
        pygame.draw.polygon(self.surface, _DRONE, marker)
        self.surface.blit(self.small.render("z (m)", True, _INK), (x0 + 10, 12))
        self.surface.blit(self.small.render(f"{z:.2f}", True, _INK), (bar_x + 19, tip + 8))
