"""Headless, batched, deterministic renderer: world states -> RGB frames.

The environment and the datasets draw with this one module, so a frame rendered from a
stored world state equals the frame the environment showed. The look follows the
original's allocentric view (colours, draw order, 2-px outlines, googly eyes); edges are
anti-aliased with an analytic signed-distance coverage. No display, no OpenGL: scenes
are compiled once into flat primitive tables and rasterised by a numba kernel, in
parallel over frames for batches.

Bump ``RENDERER_VERSION`` whenever pixels change; every dataset records it.
"""

from __future__ import annotations

import colorsys
import math
import os
import re
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Final, TypeGuard

import numba
import numpy as np
from numpy.typing import NDArray

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import Embodiment, get_embodiment

RENDERER_VERSION: Final = 1
VIEWS: Final = ("allo", "ego")
EGO_ROBOT_FROM_BOTTOM: Final = 0.15  # the ego camera puts the robot 15 % above the bottom edge
OUTLINE_HALF_WIDTH: Final = 1.0  # px: outlines are 2 px wide at every resolution, as in the original
PUPIL_OFFSET: Final = 0.07 * g.ROBOT_RADIUS
SHIFT: Final = 0.5  # px; see _draw
# Below this many frames, threads cost more than they save (and OpenMP's spinning workers slow
# whatever runs next, e.g. a torch update between env steps).
PARALLEL_MIN_BATCH: Final = 64


def _rgb(r: int, g_: int, b: int) -> tuple[float, float, float]:
    return (r / 255, g_ / 255, b / 255)


def lighten(rgb: tuple[float, float, float], times: float = 1.0) -> tuple[float, float, float]:
    """The original's colour lightening: shrink the HLS distance to white by 1.4 ** times."""
    h, l, s = colorsys.rgb_to_hls(*rgb)
    return colorsys.hls_to_rgb(h, 1 - (1 - l) / 1.4**times, s)


def darken(rgb: tuple[float, float, float]) -> tuple[float, float, float]:
    """The original's outline shade: 90 % of the HLS lightness."""
    h, l, s = colorsys.rgb_to_hls(*rgb)
    return colorsys.hls_to_rgb(h, l * 0.9, s)


def to_bytes(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    """A [0, 1] colour as the original rounds it to 0-255."""
    return tuple(int(v) for v in np.round(np.asarray(rgb) * 255))  # type: ignore[return-value]


# Berkeley-brand base colours, lightened 1.7x as in the original.
BASE_COLORS: Final = {
    "blue": lighten(_rgb(0x3B, 0x7E, 0xA1), 1.7),
    "yellow": lighten(_rgb(0xFD, 0xB5, 0x15), 1.7),
    "red": lighten(_rgb(0xEE, 0x1F, 0x60), 1.7),
    "green": lighten(_rgb(0x85, 0x94, 0x38), 1.7),
}
_HEX_COLOR: Final = re.compile(r"#[0-9a-f]{6}")


def base_color(colour: str) -> tuple[float, float, float]:
    """RGB in [0, 1] of a colour name of ``COLOR_NAMES`` (``BASE_COLORS``) or of a ``"#rrggbb"`` string."""
    if colour in BASE_COLORS:
        return BASE_COLORS[colour]
    return _rgb(int(colour[1:3], 16), int(colour[3:5], 16), int(colour[5:7], 16))


GREY: Final = _rgb(162, 163, 175)
BACKGROUND: Final = lighten(GREY, 4)
WHITE: Final = (1.0, 1.0, 1.0)
PUPIL: Final = (0.1, 0.1, 0.1)

# Pose slots a primitive can be attached to.
F_ROBOT, F_DEBRIS, F_FINGER, F_PUPIL, F_WORLD = 0, 1, 4, 6, 8
N_FRAMES: Final = 9


@dataclass(frozen=True)
class SceneStyle:
    """What a frame depends on besides the world state: constant for an episode.

    Attributes:
        embodiment: lowercase embodiment name.
        debris_shapes: type of each debris.
        debris_colors: colour of each debris: a name of ``COLOR_NAMES`` (X-MAGICAL's palette) or
            ``"#rrggbb"`` (any other colour, drawn as the base colour: fill, darker outline).
        goal_color: colour of the goal zone, the same way (drawn lightened, outlined in the colour).
        view: ``"allo"`` (fixed camera on the arena) or ``"ego"`` (robot-centred, facing up).
    """

    embodiment: str = "mediumstick"
    debris_shapes: tuple[str, ...] = ("square",) * g.NUM_DEBRIS
    debris_colors: tuple[str, ...] = ("red",) * g.NUM_DEBRIS
    goal_color: str = "red"
    view: str = "allo"

    def __post_init__(self) -> None:
        get_embodiment(self.embodiment)
        if self.view not in VIEWS:
            raise ValueError(f"unknown view {self.view!r}; choose one of {list(VIEWS)}")
        for name in self.debris_shapes:
            if name not in g.DEBRIS_SHAPES:
                raise ValueError(f"unknown debris shape {name!r}; choose from {list(g.DEBRIS_SHAPES)}")
        for name in (*self.debris_colors, self.goal_color):
            if name not in g.COLOR_NAMES and not (isinstance(name, str) and _HEX_COLOR.fullmatch(name)):
                raise ValueError(f"unknown colour {name!r}; choose from {list(g.COLOR_NAMES)} or give '#rrggbb'")
        if len(self.debris_shapes) != g.NUM_DEBRIS or len(self.debris_colors) != g.NUM_DEBRIS:
            raise ValueError(f"need exactly {g.NUM_DEBRIS} debris shapes and colours")


class _Tables:
    """A scene compiled to flat arrays for the kernel, primitives in draw order."""

    def __init__(self) -> None:
        self.kind: list[int] = []  # 0 = union of convex polygons, 1 = circle
        self.frame: list[int] = []
        self.fill: list[tuple[float, float, float]] = []
        self.line: list[tuple[float, float, float]] = []
        self.half_width: list[float] = []
        self.circle: list[tuple[float, float, float]] = []
        self.part_range: list[tuple[int, int]] = []
        self.vert_range: list[tuple[int, int]] = []
        self.verts: list[NDArray[np.float64]] = []
        self._n_verts = 0

    def _add(self, kind, frame, fill, line, circle, parts) -> None:
        self.kind.append(kind)
        self.frame.append(frame)
        self.fill.append(to_bytes(fill))
        self.line.append(to_bytes(line if line is not None else fill))
        self.half_width.append(OUTLINE_HALF_WIDTH if line is not None else 0.0)
        self.circle.append(circle)
        first = len(self.vert_range)
        for p in parts:
            self.vert_range.append((self._n_verts, self._n_verts + len(p)))
            self.verts.append(np.asarray(p, dtype=np.float64))
            self._n_verts += len(p)
        self.part_range.append((first, len(self.vert_range)))

    def polygons(self, frame: int, parts, fill, line=None) -> None:
        self._add(0, frame, fill, line, (0.0, 0.0, 0.0), parts)

    def disc(self, frame: int, centre: tuple[float, float], radius: float, fill, line=None) -> None:
        self._add(1, frame, fill, line, (centre[0], centre[1], radius), [])

    def arrays(self) -> tuple:
        verts = np.concatenate(self.verts) if self.verts else np.zeros((0, 2))
        return (
            np.array(self.kind, np.int64),
            np.array(self.frame, np.int64),
            np.array(self.fill, np.float64),
            np.array(self.line, np.float64),
            np.array(self.half_width, np.float64),
            np.array(self.circle, np.float64),
            np.array(self.part_range, np.int64).reshape(-1, 2),
            np.array(self.vert_range, np.int64).reshape(-1, 2),
            verts,
        )


def _compile_scene(style: SceneStyle) -> tuple[tuple, NDArray[np.float64]]:
    """Primitive tables for a scene (arena and goal first), and the eye centres ``(2, 2)``."""
    t = _Tables()
    t.polygons(F_WORLD, [g.rect_vertices(2 * g.ARENA_HALF, 2 * g.ARENA_HALF)], WHITE, GREY)
    goal = base_color(style.goal_color)
    goal_box = g.rect_vertices(g.GOAL_RIGHT - g.GOAL_LEFT, g.GOAL_TOP - g.GOAL_BOTTOM)
    goal_box = goal_box + ((g.GOAL_LEFT + g.GOAL_RIGHT) / 2, (g.GOAL_BOTTOM + g.GOAL_TOP) / 2)
    t.polygons(F_WORLD, [goal_box], lighten(goal, 2), goal)

    for i, (shape, colour) in enumerate(zip(style.debris_shapes, style.debris_colors)):
        base = base_color(colour)
        geo = g.DEBRIS_GEOMETRY[shape]
        if shape == "circle":
            t.disc(F_DEBRIS + i, (0.0, 0.0), geo.circle_radius, base, darken(base))
        elif shape == "star":
            t.polygons(F_DEBRIS + i, geo.parts, darken(base))
            inner = g.star_convex_parts(g.STAR_OUTER - g.STAR_INSET, g.STAR_INNER - g.STAR_INSET)
            t.polygons(F_DEBRIS + i, inner, base)
        else:
            t.polygons(F_DEBRIS + i, geo.parts, base, darken(base))

    emb = get_embodiment(style.embodiment)
    if emb.is_gripper:
        for side in (0, 1):
            t.polygons(F_FINGER + side, g.finger_polygons(2 * side - 1), GREY)
        for side in (0, 1):
            t.polygons(F_FINGER + side, g.finger_inner_polygons(2 * side - 1), BACKGROUND)
        t.disc(F_ROBOT, (0.0, 0.0), g.ROBOT_RADIUS, GREY, darken(GREY))
    else:
        t.polygons(F_ROBOT, [emb.body_vertices()], GREY, darken(GREY))
    ex, ey = emb.eye_offset
    eyes = np.array([(-ex, ey), (ex, ey)])
    for side in (0, 1):
        t.disc(F_ROBOT, tuple(eyes[side]), 0.2 * g.ROBOT_RADIUS, WHITE)
        t.disc(F_PUPIL + side, (0.0, 0.0), 0.12 * g.ROBOT_RADIUS, PUPIL)
    return t.arrays(), eyes


N_STATIC: Final = 2  # arena floor and goal: pre-drawn once for the fixed allocentric camera


@numba.njit(cache=True, nogil=True)
def _poses(state, eyes, poses):  # pragma: no cover - compiled
    rx, ry, ra = state[0], state[1], state[2]
    c, s = math.cos(ra), math.sin(ra)
    for k in range(3):
        poses[F_ROBOT, k] = state[k]
    for i in range(3):
        for k in range(3):
            poses[F_DEBRIS + i, k] = state[3 + 3 * i + k]
    for i in range(2):
        for k in range(3):
            poses[F_FINGER + i, k] = state[14 + 3 * i + k]
        lag = state[12 + i] - ra
        lx = eyes[i, 0] - math.sin(lag) * PUPIL_OFFSET
        ly = eyes[i, 1] + math.cos(lag) * PUPIL_OFFSET
        poses[F_PUPIL + i, 0] = rx + c * lx - s * ly
        poses[F_PUPIL + i, 1] = ry + s * lx + c * ly
        poses[F_PUPIL + i, 2] = 0.0
    poses[F_WORLD, 0] = 0.0
    poses[F_WORLD, 1] = 0.0
    poses[F_WORLD, 2] = 0.0


@numba.njit(cache=True, nogil=True)
def _camera(state, ego, height, width, cam):  # pragma: no cover - compiled
    """World -> pixel affine map [[a, b, tx], [c, d, ty]] (pixel y grows downwards)."""
    sx = width / (2 * g.VIEW_HALF)
    sy = height / (2 * g.VIEW_HALF)
    if not ego:
        cam[0, 0], cam[0, 1], cam[0, 2] = sx, 0.0, g.VIEW_HALF * sx
        cam[1, 0], cam[1, 1], cam[1, 2] = 0.0, -sy, height - g.VIEW_HALF * sy
        return
    rx, ry, ra = state[0], state[1], state[2]
    c, s = math.cos(-ra), math.sin(-ra)
    # p' = R(-a) (p - r); px = W/2 + sx p'.x; py = H - (0.15 H + sy p'.y)
    cam[0, 0], cam[0, 1] = sx * c, -sx * s
    cam[1, 0], cam[1, 1] = -sy * s, -sy * c
    cam[0, 2] = 0.5 * width - (cam[0, 0] * rx + cam[0, 1] * ry)
    cam[1, 2] = height * (1.0 - EGO_ROBOT_FROM_BOTTOM) - (cam[1, 0] * rx + cam[1, 1] * ry)


@numba.njit(cache=True, nogil=True)
def _draw(
    img, cam, poses, p_start, kind, frame, fill, line, half_width, circle, part_range, vert_range, verts, scratch
):  # pragma: no cover - compiled
    height, width = img.shape[0], img.shape[1]
    scale = math.sqrt(abs(cam[0, 0] * cam[1, 1] - cam[0, 1] * cam[1, 0]))
    for p in range(p_start, kind.shape[0]):
        fx, fy, fa = poses[frame[p], 0], poses[frame[p], 1], poses[frame[p], 2]
        c, s = math.cos(fa), math.sin(fa)
        hw = half_width[p]
        margin = hw + 1.0
        if kind[p] == 1:
            wx = fx + c * circle[p, 0] - s * circle[p, 1]
            wy = fy + s * circle[p, 0] + c * circle[p, 1]
            cx = cam[0, 0] * wx + cam[0, 1] * wy + cam[0, 2]
            cy = cam[1, 0] * wx + cam[1, 1] * wy + cam[1, 2]
            rad = circle[p, 2] * scale
            x0, x1, y0, y1 = cx - rad - margin, cx + rad + margin, cy - rad - margin, cy + rad + margin
        else:
            # Transform every part's vertices to pixels; keep edge normals and offsets in scratch.
            x0, y0, x1, y1 = 1e30, 1e30, -1e30, -1e30
            for q in range(part_range[p, 0], part_range[p, 1]):
                v0, v1 = vert_range[q, 0], vert_range[q, 1]
                mx, my = 0.0, 0.0
                for v in range(v0, v1):
                    wx = fx + c * verts[v, 0] - s * verts[v, 1]
                    wy = fy + s * verts[v, 0] + c * verts[v, 1]
                    px = cam[0, 0] * wx + cam[0, 1] * wy + cam[0, 2]
                    py = cam[1, 0] * wx + cam[1, 1] * wy + cam[1, 2]
                    scratch[v, 0], scratch[v, 1] = px, py
                    mx += px
                    my += py
                    x0, x1, y0, y1 = min(x0, px), max(x1, px), min(y0, py), max(y1, py)
                mx /= v1 - v0
                my /= v1 - v0
                for v in range(v0, v1):
                    w = v + 1 if v + 1 < v1 else v0
                    dx, dy = scratch[w, 0] - scratch[v, 0], scratch[w, 1] - scratch[v, 1]
                    norm = math.sqrt(dx * dx + dy * dy) + 1e-12
                    nx, ny = dy / norm, -dx / norm
                    off = nx * scratch[v, 0] + ny * scratch[v, 1]
                    if nx * mx + ny * my - off > 0:  # make the normal point outwards
                        nx, ny, off = -nx, -ny, -off
                    scratch[v, 2], scratch[v, 3], scratch[v, 4] = nx, ny, off
            x0, x1, y0, y1 = x0 - margin, x1 + margin, y0 - margin, y1 + margin
        # Pixel (i, j) samples the point (j - SHIFT, i - SHIFT): where the original's rounded
        # pygame fill lands (fitted to its frames), so index bounds are shifted by SHIFT too.
        i0, i1 = max(int(math.floor(y0 + SHIFT)), 0), min(int(math.ceil(y1 + SHIFT)) + 1, height)
        j0, j1 = max(int(math.floor(x0 + SHIFT)), 0), min(int(math.ceil(x1 + SHIFT)) + 1, width)
        reach = hw + 0.5  # pixels with sd beyond this get no coverage
        for i in range(i0, i1):
            qy = i - SHIFT
            lo, hi = j0, j1
            if kind[p] == 0:
                # The row's span that can be covered: each part's edge constraints bound x.
                lo, hi = j1, j0
                for q in range(part_range[p, 0], part_range[p, 1]):
                    xl, xr = -1e30, 1e30
                    for v in range(vert_range[q, 0], vert_range[q, 1]):
                        nx, rhs = scratch[v, 2], reach + scratch[v, 4] - scratch[v, 3] * qy
                        if nx > 1e-9:
                            xr = min(xr, rhs / nx)
                        elif nx < -1e-9:
                            xl = max(xl, rhs / nx)
                        elif rhs < 0:
                            xl, xr = 1e30, -1e30
                    if xl <= xr:
                        lo = min(lo, max(int(math.floor(xl + SHIFT)), j0))
                        hi = max(hi, min(int(math.ceil(xr + SHIFT)) + 1, j1))
            for j in range(lo, hi):
                qx = j - SHIFT
                if kind[p] == 1:
                    sd = math.sqrt((qx - cx) ** 2 + (qy - cy) ** 2) - rad
                else:
                    sd = 1e30
                    for q in range(part_range[p, 0], part_range[p, 1]):
                        h = -1e30
                        for v in range(vert_range[q, 0], vert_range[q, 1]):
                            h = max(h, scratch[v, 2] * qx + scratch[v, 3] * qy - scratch[v, 4])
                        sd = min(sd, h)
                total = min(max(0.5 - (sd - hw), 0.0), 1.0)
                if total <= 0.0:
                    continue
                inner = min(max(0.5 - (sd + hw), 0.0), 1.0)
                if inner >= 1.0:  # fully inside: most pixels, no blending needed
                    for k in range(3):
                        img[i, j, k] = np.uint8(fill[p, k])
                    continue
                for k in range(3):
                    val = img[i, j, k] * (1.0 - total) + line[p, k] * (total - inner) + fill[p, k] * inner
                    img[i, j, k] = np.uint8(min(int(val + 0.5), 255))


@numba.njit(cache=True, nogil=True)
def _render_one(state, out, background, ego, eyes, tables):  # pragma: no cover - compiled
    kind, frame, fill, line, half_width, circle, part_range, vert_range, verts = tables
    poses = np.empty((N_FRAMES, 3))
    cam = np.empty((2, 3))
    scratch = np.empty((verts.shape[0], 5))
    flat_out, flat_bg = out.reshape(-1), background.reshape(-1)
    for i in range(flat_out.shape[0]):  # an explicit loop: numba's 3-D slice copy is ~20x slower
        flat_out[i] = flat_bg[i]
    _poses(state, eyes, poses)
    _camera(state, ego, out.shape[0], out.shape[1], cam)
    p_start = 0 if ego else N_STATIC
    _draw(out, cam, poses, p_start, kind, frame, fill, line, half_width, circle, part_range, vert_range, verts, scratch)


@numba.njit(cache=True, parallel=True, nogil=True)
def _render_many(states, out, background, ego, eyes, tables):  # pragma: no cover - compiled
    for n in numba.prange(states.shape[0]):
        _render_one(states[n], out[n], background, ego, eyes, tables)


@numba.njit(cache=True, nogil=True)
def _render_many_serial(states, out, background, ego, eyes, tables):  # pragma: no cover - compiled
    for n in range(states.shape[0]):
        _render_one(states[n], out[n], background, ego, eyes, tables)


# numba's OpenMP layer aborts a forked child (e.g. a DataLoader worker) that starts parallel work
# after its parent did; such children render serially, which is what a worker process wants anyway.
_PARALLEL_PID: list[int] = []


def _parallel_allowed() -> bool:
    if not _PARALLEL_PID:
        _PARALLEL_PID.append(os.getpid())
    return _PARALLEL_PID[0] == os.getpid()


@numba.njit(cache=True, nogil=True)
def _render_background(out, tables):  # pragma: no cover - compiled
    kind, frame, fill, line, half_width, circle, part_range, vert_range, verts = tables
    poses = np.zeros((N_FRAMES, 3))
    cam = np.empty((2, 3))
    scratch = np.empty((verts.shape[0], 5))
    _camera(poses[0], False, out.shape[0], out.shape[1], cam)
    _draw(
        out,
        cam,
        poses,
        0,
        kind[:N_STATIC],
        frame,
        fill,
        line,
        half_width,
        circle,
        part_range,
        vert_range,
        verts,
        scratch,
    )


MAX_FRAME_SIZE: Final = 2048
"""Largest frame side in pixels (a 2048 x 2048 frame is 12 MB)."""


def _parse_size(size: int | tuple[int, int]) -> tuple[int, int]:
    want = f"an int or (height, width) of ints in [8, {MAX_FRAME_SIZE}]"

    def is_int(v: object) -> TypeGuard[int | np.integer[Any]]:
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))

    if is_int(size):
        h = w = size
    elif isinstance(size, (tuple, list)) and len(size) == 2:
        h, w = size
    else:
        raise ValueError(f"frame size must be {want}, got {size!r}")
    if not (is_int(h) and is_int(w)) or not (8 <= h <= MAX_FRAME_SIZE and 8 <= w <= MAX_FRAME_SIZE):
        raise ValueError(f"frame size must be {want}, got {size!r}")
    return int(h), int(w)


class Renderer:
    """Draws frames of one scene style at one size.

    Args:
        style: the episode's appearance (embodiment, debris shapes and colours, view).
        size: frame size in pixels, an int (square) or ``(height, width)``; default 112.
    """

    def __init__(self, style: SceneStyle, size: int | tuple[int, int] = 112):
        self.style = style
        self.height, self.width = _parse_size(size)
        self._tables, self._eyes = _compile_scene(style)
        self._ego = style.view == "ego"
        self._background = np.empty((self.height, self.width, 3), np.uint8)
        self._background[:] = to_bytes(BACKGROUND)
        if not self._ego:
            _render_background(self._background, self._tables)

    def render(self, state: NDArray[np.floating]) -> NDArray[np.uint8]:
        """One frame ``(H, W, 3)`` uint8 from one world state ``(STATE_DIM,)``."""
        out = np.empty((self.height, self.width, 3), np.uint8)
        _render_one(_as_states(state)[0], out, self._background, self._ego, self._eyes, self._tables)
        return out

    def render_batch(self, states: NDArray[np.floating], out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """Frames ``(N, H, W, 3)`` uint8 from world states ``(N, STATE_DIM)``, in parallel over N.

        Pass a C-contiguous ``out`` of that shape to reuse a buffer: for large batches, touching
        fresh memory costs about as much as drawing.
        """
        states = _as_states(states)
        shape = (states.shape[0], self.height, self.width, 3)
        if out is None:
            out = np.empty(shape, np.uint8)
        elif out.shape != shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous uint8 array of shape {shape}")
        parallel = len(states) >= PARALLEL_MIN_BATCH and _parallel_allowed()
        kernel = _render_many if parallel else _render_many_serial
        kernel(states, out, self._background, self._ego, self._eyes, self._tables)
        return out


def _as_states(states: NDArray[np.floating]) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(states, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != g.STATE_DIM:
        raise ValueError(f"world states must have shape (N, {g.STATE_DIM}) or ({g.STATE_DIM},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("world states contain NaN or inf")
    return arr


def render_states(
    states: NDArray[np.floating],
    embodiment: str | Embodiment = "mediumstick",
    size: int | tuple[int, int] = 112,
    style: SceneStyle | None = None,
) -> NDArray[np.uint8]:
    """Render world states to frames: ``(N, STATE_DIM)`` -> ``(N, H, W, 3)`` uint8.

    The default scene is the standard one (three red squares, red goal, allocentric view);
    pass ``style`` for randomised shapes or colours or the ego view. A single state
    ``(STATE_DIM,)`` gives ``(1, H, W, 3)``.
    """
    if style is None:
        name = embodiment.name if isinstance(embodiment, Embodiment) else embodiment
        style = SceneStyle(embodiment=get_embodiment(name).name)
    return get_renderer(style, size).render_batch(states)


CACHE_SIZE: Final = 64
"""Renderers kept per process, least recently used dropped first: memory stays bounded however
many styles (random shapes and colours) an env draws."""
_CACHE: OrderedDict[tuple[SceneStyle, tuple[int, int]], Renderer] = OrderedDict()


def get_renderer(style: SceneStyle, size: int | tuple[int, int] = 112) -> Renderer:
    """A shared ``Renderer`` for ``style`` at ``size`` (built once, kept among the ``CACHE_SIZE`` last used)."""
    key = (style, _parse_size(size))
    renderer = _CACHE.get(key)
    if renderer is None:
        renderer = _CACHE[key] = Renderer(style, key[1])
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return renderer
