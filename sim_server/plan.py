"""Top-down pictures of a house: `camon-sim --render-house` and `sim/frame`.

Drawn with OpenCV from the house geometry rather than rendered by MuJoCo: it
costs about a millisecond, so the server can stream it without slowing the
robots' observations.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from camon.protocol import ROBOT_RADIUS
from sim_server.houses import House

_ROOM_TINT = {
    "living_room": (214, 234, 248),
    "kitchen": (205, 240, 220),
    "dining_room": (230, 222, 245),
    "bedroom": (250, 228, 214),
    "bathroom": (245, 245, 200),
    "office": (220, 230, 230),
    "hallway": (232, 232, 232),
}
_ROBOT_COLOURS = [(40, 40, 220), (220, 90, 30), (30, 160, 30), (180, 40, 180), (20, 150, 200), (120, 80, 20),
                  (90, 90, 90), (200, 30, 120)]


class PlanView:
    """Maps world metres to pixels of a top-down image (north up)."""

    def __init__(self, house: House, px_per_m: float = 40.0, margin_px: int = 20):
        self.house = house
        self.s = px_per_m
        self.m = margin_px
        b = house.bounds
        self.w = int(math.ceil(b.w * px_per_m)) + 2 * margin_px
        self.h = int(math.ceil(b.h * px_per_m)) + 2 * margin_px
        self._base: np.ndarray | None = None

    def px(self, x: float, y: float) -> tuple[int, int]:
        b = self.house.bounds
        return (int(round(self.m + (x - b.x0) * self.s)), int(round(self.h - self.m - (y - b.y0) * self.s)))

    def _rect(self, img: np.ndarray, r, colour, thickness: int = -1) -> None:
        cv2.rectangle(img, self.px(r.x0, r.y1), self.px(r.x1, r.y0), colour, thickness)

    def base(self, labels: bool = True) -> np.ndarray:
        """Rooms, walls, doors and objects (BGR)."""
        if self._base is not None and labels:
            return self._base.copy()
        img = np.full((self.h, self.w, 3), 255, np.uint8)
        for room in self.house.rooms:
            self._rect(img, room.interior, _ROOM_TINT.get(room.type, (240, 240, 240)))
        for wall in self.house.walls:
            self._rect(img, wall, (40, 40, 40))
        for door in self.house.doors:
            self._rect(img, door.gap, (60, 170, 255))
        for obj in sorted(self.house.objects, key=lambda o: o.support is not None):
            colour = tuple(int(255 * c) for c in obj.parts[-1].rgba[2::-1])
            self._rect(img, obj.footprint, colour)
            self._rect(img, obj.footprint, (0, 0, 0), 1)
        if labels:
            font = cv2.FONT_HERSHEY_SIMPLEX
            for room in self.house.rooms:
                x, y = self.px(room.rect.x0 + 0.15, room.rect.y1 - 0.3)
                cv2.putText(img, f"{room.id}:{room.type}", (x, y), font, 0.45, (90, 30, 30), 1, cv2.LINE_AA)
            for obj in self.house.objects:
                x, y = self.px(obj.footprint.cx, obj.footprint.cy)
                text = obj.category.replace("_", " ")
                (tw, th), _ = cv2.getTextSize(text, font, 0.32, 1)
                cv2.putText(img, text, (x - tw // 2, y + th // 2), font, 0.32, (0, 0, 0), 1, cv2.LINE_AA)
            self._base = img.copy()
        return img

    def with_robots(self, poses: Iterable[tuple[int, float, float, float]], radius: float = ROBOT_RADIUS,
                    goals_found: Iterable[int] = ()) -> np.ndarray:
        img = self.base()
        for inst in goals_found:
            for obj in self.house.objects:
                if obj.instance == inst:
                    self._rect(img, obj.footprint.inflate(0.05), (0, 200, 0), 2)
        for rid, x, y, yaw in poses:
            colour = _ROBOT_COLOURS[rid % len(_ROBOT_COLOURS)]
            c = self.px(x, y)
            cv2.circle(img, c, max(3, int(radius * self.s)), colour, -1, cv2.LINE_AA)
            tip = self.px(x + 0.35 * math.cos(yaw), y + 0.35 * math.sin(yaw))
            cv2.line(img, c, tip, (0, 0, 0), 2, cv2.LINE_AA)
            cv2.putText(img, str(rid), (c[0] + 6, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        return img


def render_house_png(house: House, path: str, px_per_m: float = 60.0) -> None:
    """Write the labelled plan of a house as a PNG."""
    img = PlanView(house, px_per_m=px_per_m).base()
    if not cv2.imwrite(path, img):
        raise OSError(f"could not write {path}")
