"""The MuJoCo model of a house: walls, floors and furniture as geoms, one
mocap body and camera per robot, and each geom's (category, instance) for the
segmentation pass."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from camon.protocol import ROBOT_RADIUS
from camon.protocol.categories import CATEGORY_ID, FLOOR, ROBOT, WALL
from sim_server.houses import WALL_HEIGHT, House

if TYPE_CHECKING:
    from sim_server.world import WorldConfig


def build_mjcf(house: House, config: WorldConfig) -> tuple[str, list[tuple[int, int]]]:
    """The MJCF of a house with robots, and per geom its (category, instance)
    in declaration order (which is MuJoCo's geom id order)."""
    cam = config.camera
    fovy = math.degrees(2 * math.atan(math.tan(math.radians(cam.hfov_deg) / 2) * cam.height / cam.width))
    b = house.bounds
    extent = 10.0
    lines = [
        '<mujoco model="camon_house">',
        f'<statistic extent="{extent}" center="{b.cx:.3f} {b.cy:.3f} 1"/>',
        '<visual>',
        '<quality offsamples="0" shadowsize="0"/>',
        f'<global offwidth="{max(cam.width, 64)}" offheight="{max(cam.height, 64)}"/>',
        # near/far are fractions of the extent: 5 cm and 40 m.
        '<map znear="0.005" zfar="4"/>',
        '<headlight ambient="0.45 0.45 0.45" diffuse="0.35 0.35 0.35" specular="0 0 0"/>',
        '</visual>',
        '<worldbody>',
        '<light directional="true" castshadow="false" dir="0.3 0.2 -1" diffuse="0.5 0.5 0.5"/>',
    ]
    labels: list[tuple[int, int]] = []

    def geom(name: str, shape: str, pos, size, rgba, cat: int, inst: int) -> None:
        p = " ".join(f"{v:.4f}" for v in pos)
        s = " ".join(f"{v:.4f}" for v in size)
        c = " ".join(f"{v:.3f}" for v in rgba)
        lines.append(f'<geom name={quoteattr(name)} type="{shape}" pos="{p}" size="{s}" rgba="{c}" '
                     f'contype="0" conaffinity="0"/>')
        labels.append((cat, inst))

    floor_tints = {"bathroom": (0.82, 0.84, 0.86), "kitchen": (0.78, 0.76, 0.70), "hallway": (0.70, 0.66, 0.60)}
    for room in house.rooms:
        r = room.rect
        tint = floor_tints.get(room.type, (0.62, 0.50, 0.38))
        geom(f"floor_{room.id}", "box", (r.cx, r.cy, -0.01), (r.w / 2, r.h / 2, 0.01), (*tint, 1), FLOOR, 0)
    for i, w in enumerate(house.walls):
        geom(f"wall_{i}", "box", (w.cx, w.cy, WALL_HEIGHT / 2), (w.w / 2, w.h / 2, WALL_HEIGHT / 2),
             (0.88, 0.86, 0.80, 1), WALL, 0)
    for obj in house.objects:
        cid = CATEGORY_ID[obj.category]
        for k, p in enumerate(obj.parts):
            if p.shape == "cylinder":
                geom(f"obj{obj.instance}_{obj.category}_{k}", "cylinder", (p.x, p.y, p.z), (p.hx, p.hz), p.rgba,
                     cid, obj.instance)
            else:
                geom(f"obj{obj.instance}_{obj.category}_{k}", "box", (p.x, p.y, p.z), (p.hx, p.hy, p.hz), p.rgba,
                     cid, obj.instance)
    for rid in range(config.num_robots):
        hue = (rid * 0.61803) % 1.0
        rgba = (0.3 + 0.6 * hue, 0.35, 0.9 - 0.6 * hue, 1)
        lines.append(f'<body name="robot{rid}" mocap="true" pos="0 0 0">')
        lines.append(f'<geom name="robot{rid}_body" type="cylinder" pos="0 0 0.3" size="{ROBOT_RADIUS} 0.3" '
                     f'rgba="{rgba[0]:.3f} {rgba[1]:.3f} {rgba[2]:.3f} 1" contype="0" conaffinity="0"/>')
        labels.append((ROBOT, 0))
        # MuJoCo cameras look along their -z with +y up: x right = world -y,
        # y up = world +z, so yaw 0 looks along world +x.
        lines.append(f'<camera name="cam{rid}" pos="0 0 {config.camera.camera_height}" xyaxes="0 -1 0 0 0 1" '
                     f'fovy="{fovy:.4f}"/>')
        lines.append('</body>')
    lines += ['</worldbody>', '</mujoco>']
    return "\n".join(lines), labels
