"""Drawing of the networked arms with pygame (imported lazily; works headless).

One frame, ``Renderer.size`` = (1000, 640) pixels by default, has two parts:

* the **task-space view** (left, a square ``view_px`` pixels wide): all arms in ONE shared
  frame.  The consensus is defined with each end-effector in its own base frame, so every
  arm's base is drawn at the origin of the shared frame; each arm has its own colour
  (:data:`ARM_COLOURS`, robot ``i + 1`` in the legend).  On top: a 1 m grid, each operator's
  target (cross in a ring), the consensus point (black dot) and its trace over the last
  :data:`TRACE_SECONDS` of simulated time, the operator force arrow at the operated
  end-effector (length :data:`ARROW_METRES` per ``max_force``), and, when a mouse device holds
  the arm, the virtual-coupling spring from the end-effector to the cursor.
* the **side panel** (right): the HUD (time, alpha, KI for the kinematic controller, effort so
  far, shift since engagement, distance to the target, return so far, status and any notes)
  and an inset of the interaction graph: one node per arm (its colour, label ``i + 1`` and
  gamma_i of Lemma 1), one arrow ``j -> i`` per edge ``w_ij > 0`` (arm i receives from arm j)
  labelled with its weight and delay (one summary line when all edges share them).

The mapping between pixels of the view and metres in the shared frame is affine and isotropic,
``x = x_min + px / scale``, ``y = y_max - py / scale`` (:meth:`Renderer.pixel_to_task`,
:meth:`Renderer.task_to_pixel`), with the view box ``[-0.35 L, 1.05 L] x [-0.5 L, 0.9 L]``
for the largest arm reach ``L`` and ``scale = view_px / (1.4 L)`` pixels per metre.

Every frame is drawn once onto an off-screen ``pygame.Surface``.  ``draw`` returns that
surface's pixels as an ``(H, W, 3)`` uint8 array (the ``rgb_array`` frame) and ``show`` blits the
same surface to the window (``human``), so both modes show identical pixels.  The numbers the
HUD printed are kept, unformatted, in :attr:`Renderer.last_hud`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pygame

__all__ = ["Renderer", "Scene", "scene_from_task", "ARM_COLOURS", "TRACE_SECONDS", "ARROW_METRES"]

#: Distinct colours of the arms (robot i + 1 uses entry i modulo the length).
ARM_COLOURS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
#: Simulated seconds of consensus history drawn as its trace.
TRACE_SECONDS = 10.0
#: Length in metres of the force arrow of a force of ``max_force``.
ARROW_METRES = 1.0

BACKGROUND = (252, 252, 250)
PANEL_BG = (238, 240, 244)
GRID = (225, 225, 225)
AXIS = (190, 190, 190)
TEXT = (20, 20, 25)
MUTED = (95, 95, 105)
FORCE = (170, 0, 150)
TARGET = (0, 0, 0)
TRACE = (90, 90, 90)
SPRING = (120, 120, 120)
BAD = (200, 30, 30)

DEFAULT_SIZE = (1000, 640)
_LIMIT_PX = 20000  # far-off points are clipped to this many pixels (never absurd values for pygame)


def _colour(i: int) -> tuple:
    return ARM_COLOURS[i % len(ARM_COLOURS)]


def _lighter(c, f: float = 0.45) -> tuple:
    return tuple(int(round(v + (255 - v) * f)) for v in c)


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


@dataclass
class Scene:
    """Everything one frame shows.  Arrays are in SI units in the shared task frame.

    ``targets``, ``forces`` and ``operators`` map an arm index to the operator's target (m),
    force (N) and a dict of its HUD numbers (``effort_l2``, ``effort_l1``, ``distance``,
    ``return``; ``None`` where unknown) keyed by agent name in ``agents``.  ``world`` keys the
    consensus trace (one per world of a vector env)."""

    q: np.ndarray  # (n, 2) joint angles, rad
    x: np.ndarray  # (n, 2) end-effector positions, each in its own base frame, m
    consensus: np.ndarray  # (2,)
    targets: dict
    forces: dict
    max_force: float
    time: float
    status: str
    shift_norm: float
    agents: dict  # agent name -> arm index
    operators: dict  # agent name -> {"effort_l2", "effort_l1", "distance", "return"}
    alpha: float
    controller: str
    KI: object = None
    weights: np.ndarray | None = None
    delays: np.ndarray | None = None
    gamma: np.ndarray | None = None
    failed: bool | None = None  # the closed loop failed (info "failed"; None if the env does not say)
    failure_price: float | None = None  # the price charged in the last reward when it failed
    cursor: np.ndarray | None = None  # task-space point the virtual coupling pulls toward
    notes: tuple = ()
    world: int = 0
    extra: dict = field(default_factory=dict)


def scene_from_task(task, b: int = 0, *, returns: dict | None = None, cursor=None, notes=(), extra=None) -> Scene:
    """The :class:`Scene` of world ``b`` of an :class:`~consensus_env.envs.core.OperatorTask`.

    Every HUD number is read from ``task.info`` (so it equals the env's infos); ``return`` comes
    from ``info["return"]`` when the task provides it, else from ``returns[agent]`` when given,
    else it is unknown (``None``, drawn as "n/a")."""
    from ..cell import scenario_KI

    cfg, n = task.cfg, task.n
    sc = cfg.scenario
    infos = {name: task.info(b, a) for a, name in enumerate(cfg.agents)}
    first = infos[cfg.agents[0]]
    operators = {}
    for name, info in infos.items():
        ret = info.get("return")
        if ret is None and returns is not None:
            ret = returns.get(name)
        operators[name] = {
            "effort_l2": info["effort_l2"],
            "effort_l1": info["effort_l1"],
            "distance": info["distance"],
            "return": ret,
        }
    arms = cfg.arms
    net = sc.network
    return Scene(
        q=np.array(task.loop.q[b * n : (b + 1) * n]),
        x=np.array(task.loop.x[b * n : (b + 1) * n]),
        consensus=np.asarray(first["consensus"]),
        targets={int(arms[a]): np.array(task.targets[b, a]) for a in range(task.A)},
        forces={int(arms[a]): np.array(task.F[b, a]) for a in range(task.A)},
        max_force=cfg.max_force,
        time=first["time"],
        status=first["status"],
        shift_norm=first["shift_norm"],
        agents={name: int(arm) for name, arm in cfg.operators},
        operators=operators,
        alpha=sc.alpha,
        controller=sc.controller,
        KI=scenario_KI(sc),
        weights=np.asarray(net.weights),
        delays=np.asarray(net.delays),
        gamma=np.asarray(net.gamma),
        failed=first.get("failed"),
        failure_price=first.get("failure_price"),
        cursor=None if cursor is None else np.asarray(cursor, dtype=float),
        notes=tuple(notes),
        world=b,
        extra=dict(extra or {}),
    )


def _fmt(v, spec: str = ".4g", unit: str = "") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (tuple, list, np.ndarray)):
        return "(" + ", ".join(format(float(u), spec) for u in np.ravel(v)) + ")" + unit
    return format(float(v), spec) + unit


class Renderer:
    """Draws :class:`Scene` frames (see the module doc for the layout and the pixel mapping).

    ``arms``: the scenario's :class:`~consensus_env.model.ArmParams` (their reach sets the
    view); ``fps``: frames per second of ``human`` mode; ``size``: (width, height) in pixels,
    at least (800, 600)."""

    def __init__(self, arms, fps: float, *, size=DEFAULT_SIZE):
        self.arms = tuple(arms)
        self.n = len(self.arms)
        if not self.arms:
            raise ValueError(f"arms must be a non-empty sequence of ArmParams, got {arms!r}")
        try:
            w, h = (int(v) for v in size)
        except (TypeError, ValueError):
            raise ValueError(f"size must be (width, height) in pixels, got {size!r}") from None
        if w < 800 or h < 600:
            raise ValueError(f"size must be at least (800, 600) pixels, got {size!r}")
        self.size = (w, h)
        self.fps = fps
        self.reach = max(a.l1 + a.l2 for a in self.arms)
        self.view_px = min(h, w - 300)
        L = self.reach
        self.view = (-0.35 * L, 1.05 * L, -0.5 * L, 0.9 * L)  # x_min, x_max, y_min, y_max (m)
        self.scale = self.view_px / (self.view[1] - self.view[0])  # pixels per metre
        self.last_hud: dict = {}
        self.last_hud_lines: list[str] = []
        self._traces: dict = {}
        self._surface: pygame.Surface | None = None
        self._window = None
        self._clock: pygame.time.Clock | None = None
        self._pg = None
        self._fonts: dict = {}

    # --- pygame ---------------------------------------------------------------------------------
    def _pygame(self):
        if self._pg is None:
            try:
                import pygame
            except ImportError as exc:  # pragma: no cover - depends on the extra
                raise ImportError("rendering needs pygame: pip install 'consensus_env[render]'") from exc
            pygame.font.init()
            self._pg = pygame
        return self._pg

    def _font(self, size: int, bold: bool = False):
        key = (size, bold)
        if key not in self._fonts:
            font = self._pygame().font.Font(None, size)  # pygame's bundled default font: no system fonts needed
            font.set_bold(bold)
            self._fonts[key] = font
        return self._fonts[key]

    # --- mapping --------------------------------------------------------------------------------
    def task_to_pixel(self, p) -> tuple[int, int]:
        """Pixel (column, row) of the shared-frame point ``p`` (m), clipped far outside the view."""
        x_min, _, _, y_max = self.view
        px = float(np.clip((p[0] - x_min) * self.scale, -_LIMIT_PX, _LIMIT_PX))
        py = float(np.clip((y_max - p[1]) * self.scale, -_LIMIT_PX, _LIMIT_PX))
        return int(round(px)), int(round(py))

    def pixel_to_task(self, pos) -> np.ndarray:
        """The shared-frame point (m) under pixel ``pos`` = (column, row) of the frame."""
        x_min, _, _, y_max = self.view
        return np.array([x_min + float(pos[0]) / self.scale, y_max - float(pos[1]) / self.scale])

    # --- drawing --------------------------------------------------------------------------------
    def draw(self, scene: Scene) -> np.ndarray:
        """Draw ``scene`` onto the frame surface; return it as an (H, W, 3) uint8 array."""
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a Scene, got {type(scene).__name__}")
        pg = self._pygame()
        if self._surface is None:
            self._surface = pg.Surface(self.size)
        surf = self._surface
        surf.fill(BACKGROUND)
        self._update_trace(scene)
        self._draw_grid(surf)
        self._draw_arms(surf, scene)
        self._draw_trace(surf, scene)
        self._draw_markers(surf, scene)
        self._draw_legend(surf, scene)
        self._draw_side(surf, scene)
        return self._pixels(surf)

    def _pixels(self, surf) -> np.ndarray:
        w, h = surf.get_size()
        raw = self._pygame().image.tobytes(surf, "RGB")  # row-major RGB: the (H, W, 3) layout, fast
        return np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 3).copy()

    def _update_trace(self, scene: Scene) -> None:
        trace = self._traces.setdefault(scene.world, [])
        t = float(scene.time)
        if trace and t < trace[-1][0]:
            trace.clear()  # time went back: a new episode
        if not _finite(scene.consensus):
            return
        if trace and t == trace[-1][0]:
            trace[-1] = (t, np.array(scene.consensus, dtype=float))
        else:
            trace.append((t, np.array(scene.consensus, dtype=float)))
        while trace and trace[0][0] < t - TRACE_SECONDS:
            trace.pop(0)

    def _draw_grid(self, surf) -> None:
        pg = self._pygame()
        x_min, x_max, y_min, y_max = self.view
        font = self._font(16)
        for gx in range(math.ceil(x_min), math.floor(x_max) + 1):
            px, _ = self.task_to_pixel((gx, 0))
            pg.draw.line(surf, AXIS if gx == 0 else GRID, (px, 0), (px, self.view_px - 1), 1)
            surf.blit(font.render(f"{gx} m", True, MUTED), (px + 3, self.view_px - 16))
        for gy in range(math.ceil(y_min), math.floor(y_max) + 1):
            _, py = self.task_to_pixel((0, gy))
            pg.draw.line(surf, AXIS if gy == 0 else GRID, (0, py), (self.view_px - 1, py), 1)
            if gy != 0:
                surf.blit(font.render(f"{gy} m", True, MUTED), (3, py - 14))
        pg.draw.rect(surf, AXIS, (0, 0, self.view_px, self.view_px), 1)

    def _draw_trace(self, surf, scene: Scene) -> None:
        pts = [self.task_to_pixel(c) for _, c in self._traces.get(scene.world, [])]
        if len(pts) >= 2:
            self._pygame().draw.lines(surf, TRACE, False, pts, 2)

    def _draw_arms(self, surf, scene: Scene) -> None:
        pg = self._pygame()
        operated = set(scene.agents.values())
        order = [i for i in range(self.n) if i not in operated] + sorted(operated)  # operated arms on top
        base = self.task_to_pixel((0.0, 0.0))
        for i in order:
            if i >= len(scene.q):
                continue
            a = self.arms[i]
            q1, tip = scene.q[i, 0], scene.x[i]
            if not _finite(scene.q[i], tip):
                continue
            elbow = self.task_to_pixel((a.l1 * math.cos(q1), a.l1 * math.sin(q1)))
            end = self.task_to_pixel(tip)
            c = _colour(i)
            wide = 2 if i in operated else 0
            pg.draw.line(surf, c, base, elbow, 6 + wide)
            pg.draw.line(surf, _lighter(c, 0.25), elbow, end, 4 + wide)
            pg.draw.circle(surf, (40, 40, 40), elbow, 4)
            pg.draw.circle(surf, c, end, 6 + wide)
            pg.draw.circle(surf, (40, 40, 40), end, 6 + wide, 1)
        pg.draw.circle(surf, (30, 30, 30), base, 7)
        pg.draw.circle(surf, (250, 250, 250), base, 3)

    def _arrow(self, surf, colour, start, end, width: int = 3, head: float = 12) -> None:
        pg = self._pygame()
        dx, dy = end[0] - start[0], end[1] - start[1]
        length = math.hypot(dx, dy)
        if length < 1.0:
            return
        ux, uy = dx / length, dy / length
        head = min(head, 0.6 * length)
        base = (end[0] - ux * head, end[1] - uy * head)
        pg.draw.line(surf, colour, start, (int(round(base[0])), int(round(base[1]))), width)
        left = (base[0] - uy * head * 0.5, base[1] + ux * head * 0.5)
        right = (base[0] + uy * head * 0.5, base[1] - ux * head * 0.5)
        pg.draw.polygon(surf, colour, [end, left, right])

    def _draw_markers(self, surf, scene: Scene) -> None:
        pg = self._pygame()
        for tgt in scene.targets.values():
            if _finite(tgt):
                px, py = self.task_to_pixel(tgt)
                pg.draw.circle(surf, TARGET, (px, py), 10, 2)
                pg.draw.line(surf, TARGET, (px - 14, py), (px + 14, py), 2)
                pg.draw.line(surf, TARGET, (px, py - 14), (px, py + 14), 2)
        if _finite(scene.consensus):
            c = self.task_to_pixel(scene.consensus)
            pg.draw.circle(surf, (255, 255, 255), c, 8)
            pg.draw.circle(surf, (0, 0, 0), c, 6)
        font = self._font(18)
        for arm, F in scene.forces.items():
            if arm >= len(scene.x) or not _finite(scene.x[arm], F):
                continue
            tip = np.asarray(scene.x[arm], dtype=float)
            start = self.task_to_pixel(tip)
            if scene.cursor is not None and _finite(scene.cursor):
                cur = self.task_to_pixel(scene.cursor)
                pg.draw.line(surf, SPRING, start, cur, 1)
                pg.draw.circle(surf, SPRING, cur, 7, 2)
            end = self.task_to_pixel(tip + np.asarray(F, dtype=float) / scene.max_force * ARROW_METRES)
            self._arrow(surf, FORCE, start, end)
            mag = float(np.hypot(*F))
            if mag > 0:
                label = font.render(f"{mag:.1f} N", True, FORCE)
                lx = min(max(end[0] + 6, 0), self.view_px - label.get_width() - 4)
                ly = min(max(end[1] - 8, 0), self.view_px - label.get_height() - 4)
                surf.blit(label, (lx, ly))

    def _draw_legend(self, surf, scene: Scene) -> None:
        pg = self._pygame()
        font = self._font(18)
        operated = {arm: name for name, arm in scene.agents.items()}
        x0, y0 = 8, 8
        box_w = 24 + max(font.size(f"robot {i + 1}  <- {operated.get(i, '')}")[0] for i in range(self.n))
        box_w = max(box_w, font.size(f"o  consensus (trace: last {TRACE_SECONDS:g} s)")[0]) + 8
        pg.draw.rect(surf, (255, 255, 255), (x0 - 4, y0 - 4, box_w, 18 * self.n + 48))
        pg.draw.rect(surf, AXIS, (x0 - 4, y0 - 4, box_w, 18 * self.n + 48), 1)
        for i in range(self.n):
            y = y0 + 18 * i
            pg.draw.rect(surf, _colour(i), (x0, y + 3, 18, 10))
            label = f"robot {i + 1}" + (f"  <- {operated[i]}" if i in operated else "")
            surf.blit(font.render(label, True, TEXT), (x0 + 24, y))
        y = y0 + 18 * self.n + 6
        surf.blit(font.render(f"o  consensus (trace: last {TRACE_SECONDS:g} s)", True, TEXT), (x0, y))
        surf.blit(font.render("+  target      -> operator force", True, TEXT), (x0, y + 18))

    def _draw_side(self, surf, scene: Scene) -> None:
        pg = self._pygame()
        x0 = self.view_px
        w, h = self.size
        pg.draw.rect(surf, PANEL_BG, (x0, 0, w - x0, h))
        hud, lines = self._hud(scene)
        self.last_hud, self.last_hud_lines = hud, lines
        big, small = self._font(24, bold=True), self._font(22)
        y = 10
        surf.blit(big.render("consensus_env", True, TEXT), (x0 + 12, y))
        y += 30
        for text, colour in lines:
            surf.blit(small.render(text, True, colour), (x0 + 12, y))
            y += 22
        self._draw_graph(surf, scene, (x0 + 6, max(y + 8, h - 330), w - x0 - 12, min(330, h - y - 14)))

    def _hud(self, scene: Scene):
        hud = {
            "time": float(scene.time),
            "alpha": float(scene.alpha),
            "controller": scene.controller,
            "status": scene.status,
            "shift_norm": float(scene.shift_norm),
        }
        if scene.KI is not None:  # a controller with a PI servo
            hud["KI"] = scene.KI
        lines = [(f"t = {_fmt(scene.time, '.2f')} s   status: {scene.status}", TEXT if scene.status == "ok" else BAD)]
        gains = f"alpha = {_fmt(scene.alpha)}   {scene.controller}"
        if scene.KI is not None:
            gains += f"   KI = {_fmt(scene.KI)}"
        lines.append((gains, TEXT))
        hud["failed"] = scene.failed
        if scene.failed:
            hud["failure_price"] = scene.failure_price
            lines.append((f"closed loop FAILED: price {_fmt(scene.failure_price)} in the last reward", BAD))
        lines.append((f"shift since engagement = {_fmt(scene.shift_norm, '.4f')} m", TEXT))
        per = {}
        for name, vals in scene.operators.items():
            per[name] = dict(vals)
            prefix = f"{name}: " if len(scene.operators) > 1 else ""
            lines.append((f"{prefix}effort |F|² dt so far = {_fmt(vals['effort_l2'], '.4g')} N²s", TEXT))
            lines.append((f"{prefix}effort |F| dt so far = {_fmt(vals['effort_l1'], '.4g')} N s", TEXT))
            lines.append((f"{prefix}distance to target = {_fmt(vals['distance'], '.4f')} m", TEXT))
            lines.append((f"{prefix}return = {_fmt(vals['return'], '.4f')}", TEXT))
        first = next(iter(per.values()))
        hud.update({k: first[k] for k in ("effort_l2", "effort_l1", "distance", "return")})
        hud["operators"] = per
        for note in scene.notes:
            lines.append((str(note), MUTED))
        hud["notes"] = tuple(str(n) for n in scene.notes)
        hud.update(scene.extra)
        return hud, lines

    def _draw_graph(self, surf, scene: Scene, rect) -> None:
        pg = self._pygame()
        x, y, w, h = rect
        if scene.weights is None or h < 120:
            return
        pg.draw.rect(surf, (255, 255, 255), rect)
        pg.draw.rect(surf, AXIS, rect, 1)
        font, small = self._font(20), self._font(17)
        surf.blit(font.render("interaction graph (j -> i: i receives from j)", True, TEXT), (x + 6, y + 5))
        W, T = np.asarray(scene.weights), np.asarray(scene.delays)
        n = W.shape[0]
        edges = [(i, j) for i in range(n) for j in range(n) if W[i, j] > 0]
        uniform = len({(float(W[i, j]), float(T[i, j])) for i, j in edges}) <= 1
        legend_h = 20
        cx, cy = x + w / 2, y + 28 + (h - 28 - legend_h) / 2
        R = min(w / 2 - 50, (h - 28 - legend_h) / 2 - 32)
        node_r = 13
        pos = [(cx + R * math.sin(2 * math.pi * k / n), cy - R * math.cos(2 * math.pi * k / n)) for k in range(n)]
        operated = set(scene.agents.values())
        labels = []
        for i, j in edges:  # arrow from the sender j to the receiver i
            (sx, sy), (ex, ey) = pos[j], pos[i]
            d = math.hypot(ex - sx, ey - sy) or 1.0
            ux, uy = (ex - sx) / d, (ey - sy) / d
            off = 4.0 if W[j, i] > 0 else 0.0  # two-way pairs: both arrows, side by side
            ox, oy = -uy * off, ux * off
            start = (sx + ux * node_r + ox, sy + uy * node_r + oy)
            end = (ex - ux * (node_r + 2) + ox, ey - uy * (node_r + 2) + oy)
            self._arrow(surf, (110, 110, 120), start, end, width=2, head=9)
            if not uniform:  # near the receiving end, so that each label sits by its arrowhead
                f = 0.72
                labels.append(
                    (
                        f"{W[i, j]:.2g}/{T[i, j]:.3g}s",
                        start[0] + f * (end[0] - start[0]) - uy * 9,
                        start[1] + f * (end[1] - start[1]) + ux * 9,
                    )
                )
        tiny = self._font(15)
        for text, mx, my in labels:  # after every arrow: no line crosses a label
            label = tiny.render(text, True, TEXT)
            box = label.get_rect(center=(int(mx), int(my))).inflate(2, 0)
            pg.draw.rect(surf, (255, 255, 255), box)
            surf.blit(label, label.get_rect(center=(int(mx), int(my))))
        for k, (px, py) in enumerate(pos):
            c = _colour(k)
            pg.draw.circle(surf, c, (int(px), int(py)), node_r)
            if k in operated:
                pg.draw.circle(surf, FORCE, (int(px), int(py)), node_r + 4, 3)
            label = small.render(str(k + 1), True, (255, 255, 255))
            surf.blit(label, (px - label.get_width() / 2, py - label.get_height() / 2))
            if scene.gamma is not None:
                g = small.render(f"γ={scene.gamma[k]:.3g}", True, TEXT)
                gx = px - g.get_width() / 2 + (math.sin(2 * math.pi * k / n) * 30)
                gy = py - g.get_height() / 2 - (math.cos(2 * math.pi * k / n) * 26)
                surf.blit(g, (gx, gy))
        if edges:
            if uniform:
                i, j = edges[0]
                text = f"every edge: w = {W[i, j]:.3g}, delay T = {T[i, j]:.3g} s"
            else:
                text = "edge labels: weight w_ij / delay T_ij"
            surf.blit(small.render(text, True, MUTED), (x + 6, y + h - legend_h))

    # --- window ---------------------------------------------------------------------------------
    @property
    def surface(self):
        """The surface of the last drawn frame (None before the first ``draw``)."""
        return self._surface

    def open_window(self, caption: str = "consensus_env"):
        """Open (once) the display window of the frame's size and return it."""
        pg = self._pygame()
        if self._window is None:
            pg.display.init()
            self._window = pg.display.set_mode(self.size)
            pg.display.set_caption(caption)
            self._clock = pg.time.Clock()
        return self._window

    def present(self) -> None:
        """Blit the last drawn frame surface to the window and flip (no event handling, no pacing)."""
        pg = self._pygame()
        window = self.open_window()
        if self._surface is not None:
            window.blit(self._surface, (0, 0))
        pg.display.flip()

    def show(self, frame: np.ndarray | None = None) -> None:
        """``human`` mode: show the last drawn frame (or ``frame``, an (H, W, 3) array) in the
        window, keep the window responsive, and pace to ``fps`` (not under the dummy video driver)."""
        pg = self._pygame()
        if frame is not None:
            self._surface = pg.surfarray.make_surface(np.transpose(np.asarray(frame, dtype=np.uint8), (1, 0, 2)))
        self.present()
        pg.event.pump()
        if os.environ.get("SDL_VIDEODRIVER") != "dummy":
            assert self._clock is not None  # present() opened the window and its clock
            self._clock.tick(self.fps)

    def window_pixels(self) -> np.ndarray | None:
        """What the window shows now, as an (H, W, 3) uint8 array (None without a window)."""
        if self._window is None:
            return None
        return self._pixels(self._window)

    def close(self) -> None:
        if self._window is not None and self._pg is not None:
            self._pg.display.quit()
        self._window = None
        self._clock = None
