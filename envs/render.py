"""Off-screen RGB rendering of our envs with PIL (no display, no pygame), and GIFs.

    frame = render_cartpole(x, theta)             # uint8 (400, 600, 3)
    frame = env.render(state)                      # LunarLander: uint8 (400, 600, 3)
    save_gif([frame, ...], "episode.gif", fps=50)

The pictures follow Gymnasium's layout (same viewport sizes, world scale and
colours) so frames can be compared side by side.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np
from PIL import Image, ImageDraw

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)


def _canvas(width: int, height: int, color=WHITE):
    img = Image.new("RGB", (width, height), color)
    return img, ImageDraw.Draw(img)


# ------------------------------------------------------------------ cart-pole
CARTPOLE_W, CARTPOLE_H = 600, 400
CARTPOLE_X_THRESHOLD = 2.4
CARTPOLE_POLE_HALF_LENGTH = 0.5


def render_cartpole(x: float, theta: float, width: int = CARTPOLE_W, height: int = CARTPOLE_H) -> np.ndarray:
    """Cart at position `x` (m) with the pole at angle `theta` (rad, 0 = upright)."""
    img, draw = _canvas(width, height)
    scale = width / (2 * CARTPOLE_X_THRESHOLD)
    pole_w, pole_len = 10.0, scale * 2 * CARTPOLE_POLE_HALF_LENGTH
    cart_w, cart_h = 50.0, 30.0
    track_y = height - 100  # image rows grow downwards
    cx = float(x) * scale + width / 2.0
    # track
    draw.line([(0, track_y), (width, track_y)], fill=BLACK, width=1)
    # cart
    draw.rectangle([cx - cart_w / 2, track_y - cart_h / 2, cx + cart_w / 2, track_y + cart_h / 2], fill=BLACK)
    # pole: a rectangle rotated about the axle
    axle = (cx, track_y - cart_h / 4)
    c, s = math.cos(float(theta)), math.sin(float(theta))
    corners = [(-pole_w / 2, 0), (-pole_w / 2, pole_len - pole_w / 2), (pole_w / 2, pole_len - pole_w / 2), (pole_w / 2, 0)]
    # positive theta leans the pole to the right (as in Gymnasium)
    pts = [(axle[0] + u * c + v * s, axle[1] + u * s - v * c) for u, v in corners]
    draw.polygon(pts, fill=(202, 152, 101))
    r = pole_w / 2
    draw.ellipse([axle[0] - r, axle[1] - r, axle[0] + r, axle[1] + r], fill=(129, 132, 203))
    return np.asarray(img, dtype=np.uint8)


# --------------------------------------------------------------- lunar lander
LANDER_BODY_COLOR = (128, 102, 230)
LANDER_EDGE_COLOR = (77, 77, 128)
FLAG_COLOR = (204, 204, 0)


def _draw_flames(draw, to_px, hull_pos, a: float, action: int) -> None:
    """The flame of the engine `action` fires (2: main, 1 and 3: the side engines) at the hull's engine origin."""
    from possjax.envs import lunar_lander as ll

    scale = ll.SCALE
    tip, side = (math.sin(a), math.cos(a)), (-math.cos(a), math.sin(a))
    ox, oy = ll.HULL_CENTER
    c0, s0 = math.cos(a), math.sin(a)
    origin = (hull_pos[0] - (c0 * ox - s0 * oy), hull_pos[1] - (s0 * ox + c0 * oy))
    flame = (255, 140, 30)
    if action == 2:
        base = (origin[0] - tip[0] * 10 / scale, origin[1] - tip[1] * 10 / scale)
        for length, width_ in ((1.0, 0.25), (0.6, 0.15)):
            tipp = (base[0] - tip[0] * length, base[1] - tip[1] * length)
            l = (base[0] + side[0] * width_, base[1] + side[1] * width_)
            r = (base[0] - side[0] * width_, base[1] - side[1] * width_)
            draw.polygon([to_px(*l), to_px(*tipp), to_px(*r)], fill=flame if length == 1.0 else (255, 230, 90))
    elif action in (1, 3):
        direction = action - 2  # left engine (1) pushes the lander right: flame on its left
        base = (
            origin[0] + side[0] * direction * 17 / scale + tip[0] * 14 / scale,
            origin[1] + side[1] * direction * 17 / scale + tip[1] * 14 / scale,
        )
        tipp = (base[0] + side[0] * direction * 0.5, base[1] + side[1] * direction * 0.5)
        up = (base[0] + tip[0] * 0.1, base[1] + tip[1] * 0.1)
        down = (base[0] - tip[0] * 0.1, base[1] - tip[1] * 0.1)
        draw.polygon([to_px(*up), to_px(*tipp), to_px(*down)], fill=flame)


def render_lunar_lander(ground_y, pos, angle, action: int = 0) -> np.ndarray:
    """Frame of one LunarLander state (world arrays from `envs.lunar_lander`).

    ground_y: terrain heights at the 11 chunk abscissae; pos/angle: centre of mass and
    angle of hull, legs[0], legs[1]; action: the last action, drawn as a flame."""
    from possjax.envs import lunar_lander as ll

    scale = ll.SCALE
    width, height = ll.VIEWPORT_W, ll.VIEWPORT_H
    img, draw = _canvas(width, height, WHITE)

    def to_px(px, py):
        return (float(px) * scale, height - float(py) * scale)

    # as in Gymnasium: black sky above the terrain polyline, white moon below it
    ground = [to_px(x, y) for x, y in zip(ll.CHUNK_X, ground_y)]
    draw.polygon([(0, 0)] + ground + [(width, 0)], fill=BLACK)

    def body_poly(local, b):
        c, s = math.cos(float(angle[b])), math.sin(float(angle[b]))
        cx, cy = pos[b]
        return [to_px(cx + c * u - s * v, cy + s * u + c * v) for u, v in local]

    hull_local = ll.HULL_LOCAL.tolist()
    leg_local = ll.LEG_POLY.tolist()

    _draw_flames(draw, to_px, pos[0], float(angle[0]), action)  # first: under the hull

    for b, local in ((1, leg_local), (2, leg_local), (0, hull_local)):
        poly = body_poly(local, b)
        draw.polygon(poly, fill=LANDER_BODY_COLOR, outline=LANDER_EDGE_COLOR)

    # helipad flags
    for fx in (ll.HELIPAD_X1, ll.HELIPAD_X2):
        x = fx * scale
        y1 = height - ll.HELIPAD_Y * scale
        y2 = y1 - 50
        draw.line([(x, y1), (x, y2)], fill=WHITE, width=1)
        draw.polygon([(x, y2), (x, y2 + 10), (x + 25, y2 + 5)], fill=FLAG_COLOR)
    return np.asarray(img, dtype=np.uint8)


# ------------------------------------------------------------------------ gif
def save_gif(frames: Iterable[np.ndarray] | Sequence[np.ndarray], path: str, fps: float = 30) -> str:
    """Write RGB uint8 frames (H, W, 3) to an animated GIF at `fps`; returns `path`."""
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    if not images:
        raise ValueError("save_gif needs at least one frame")
    duration = max(int(round(1000.0 / fps)), 1)
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return path
