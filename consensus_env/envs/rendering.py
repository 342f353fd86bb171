"""Drawing of the networked arms with pygame (imported lazily; works headless).

Every arm is drawn in a panel of its own, in its own base frame, side by side: links, the
target ``x_h`` (cross), the network consensus point (dot), and the operator force arrow on
operated arms.
"""

from __future__ import annotations

import os

import numpy as np

PANEL = 160          # pixels per arm panel (square)


class Renderer:
    def __init__(self, arms, fps: float):
        self.arms = tuple(arms)
        self.n = len(self.arms)
        self.fps = fps
        self.reach = max(a.l1 + a.l2 for a in self.arms)
        self.scale = 0.7 * PANEL / self.reach  # the reachable right half-plane fills the panel
        self.size = (PANEL * self.n, PANEL)
        self._window = None
        self._clock = None
        self._pg = None

    def _pygame(self):
        if self._pg is None:
            try:
                import pygame
            except ImportError as exc:  # pragma: no cover - depends on the extra
                raise ImportError("rendering needs pygame: pip install 'consensus_env[render]'") from exc
            self._pg = pygame
        return self._pg

    def _to_px(self, i: int, p) -> tuple[int, int]:
        cx, cy = PANEL * i + 0.25 * PANEL, 0.6 * PANEL  # base left of centre: arms reach rightwards
        lim = 50.0 * PANEL  # far off-panel points are drawn clipped, never as absurd pixel values
        px = float(np.clip(cx + p[0] * self.scale, -lim, lim))
        py = float(np.clip(cy - p[1] * self.scale, -lim, lim))
        return int(round(px)), int(round(py))

    def draw(self, q, x, consensus, targets, forces, max_force: float) -> np.ndarray:
        """Draw a frame; returns it as an (H, W, 3) uint8 array.

        ``targets`` and ``forces`` are {arm index: (x, y)} for the operated arms."""
        pg = self._pygame()
        surf = pg.Surface(self.size)
        surf.fill((250, 250, 250))
        for i, a in enumerate(self.arms):
            pg.draw.rect(surf, (220, 220, 220), (PANEL * i, 0, PANEL, PANEL), 1)
            q1 = q[i, 0]
            elbow = (a.l1 * np.cos(q1), a.l1 * np.sin(q1))
            tip = x[i]
            if np.all(np.isfinite(q[i])) and np.all(np.isfinite(tip)):
                pg.draw.line(surf, (40, 70, 160), self._to_px(i, (0, 0)), self._to_px(i, elbow), 4)
                pg.draw.line(surf, (70, 130, 200), self._to_px(i, elbow), self._to_px(i, tip), 3)
                pg.draw.circle(surf, (20, 20, 20), self._to_px(i, (0, 0)), 4)
                pg.draw.circle(surf, (20, 20, 20), self._to_px(i, elbow), 3)
                pg.draw.circle(surf, (200, 60, 40), self._to_px(i, tip), 3)
            if np.all(np.isfinite(consensus)):
                pg.draw.circle(surf, (30, 160, 60), self._to_px(i, consensus), 4)
            for arm, tgt in targets.items():
                if arm == i:
                    px, py = self._to_px(i, tgt)
                    pg.draw.line(surf, (200, 0, 0), (px - 5, py - 5), (px + 5, py + 5), 2)
                    pg.draw.line(surf, (200, 0, 0), (px - 5, py + 5), (px + 5, py - 5), 2)
            if i in forces and np.all(np.isfinite(tip)):
                f = np.asarray(forces[i]) / max_force * 0.5 * self.reach
                pg.draw.line(surf, (230, 140, 0), self._to_px(i, tip), self._to_px(i, tip + f), 3)
        frame = np.transpose(np.array(pg.surfarray.pixels3d(surf)), (1, 0, 2)).copy()
        return frame

    def show(self, frame: np.ndarray) -> None:
        pg = self._pygame()
        if self._window is None:
            pg.display.init()
            self._window = pg.display.set_mode(self.size)
            pg.display.set_caption("consensus_env")
            self._clock = pg.time.Clock()
        pg.event.pump()
        surf = pg.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
        self._window.blit(surf, (0, 0))
        pg.display.flip()
        if os.environ.get("SDL_VIDEODRIVER") != "dummy":
            self._clock.tick(self.fps)

    def close(self) -> None:
        if self._window is not None and self._pg is not None:
            self._pg.display.quit()
        self._window = None
