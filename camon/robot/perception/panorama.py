"""Panoramas: at a waypoint the robot turns a full circle (12 frames of 30
degrees); for each room, the frame that sees most of that room is kept, for
its description."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camon.robot.perception.mapping import SemanticMap

TURNS = 12  # 12 x 30 degrees


@dataclass
class RoomView:
    room: int
    score: int  # map cells of the room that the frame sees
    rgb: np.ndarray | None
    semantic: np.ndarray
    pose: tuple[float, float, float]


class RoomViews:
    """The best frame of each room so far."""

    def __init__(self):
        self.best: dict[int, RoomView] = {}

    def add(self, smap: SemanticMap, labels: np.ndarray, depth: np.ndarray, pose: tuple[float, float, float],
            semantic: np.ndarray, rgb: np.ndarray | None = None) -> list[int]:
        """Count the room cells this frame sees (its depth points projected to
        the map, floor included); returns the rooms whose best view it became."""
        cam = smap.camera
        s = 4
        d = depth[::s, ::s]
        h, w = d.shape
        us = (np.arange(w) * s + 0.5 - cam.width / 2) / cam.fx
        valid = d > 0
        fwd = np.minimum(d, cam.depth_max)
        right = us[None, :] * fwd
        x, y, yaw = pose
        c, sn = math.cos(yaw), math.sin(yaw)
        px = x + fwd * c + right * sn
        py = y + fwd * sn - right * c
        r, col = smap.world_to_cell(px[valid], py[valid])
        ok = (r >= 0) & (r < labels.shape[0]) & (col >= 0) & (col < labels.shape[1])
        cells = np.unique(np.stack([r[ok], col[ok]]), axis=1)
        ids = labels[cells[0], cells[1]]
        improved = []
        for rid, cnt in zip(*np.unique(ids[ids > 0], return_counts=True), strict=True):
            room = int(rid) - 1
            old = self.best.get(room)
            if old is None or cnt > old.score:
                self.best[room] = RoomView(room, int(cnt), rgb, semantic, pose)
                improved.append(room)
        return improved
