"""Offscreen rendering of the robots' cameras: RGB and depth in one pass, then
a segmentation pass decoded to (category, instance) ids per pixel. Without
colour, only the segmentation pass: its depth buffer is the same geometry
through the same camera (bit-identical, checked on 540 frames of three
houses), so depth is read from it and the lit pass is skipped.

Written against MuJoCo's low-level API rather than `mujoco.Renderer` so that
one pass yields RGB and depth together. Shadows are off: on llvmpipe a shadow
map costs ~35 ms a frame, everything else about 1.5 ms.
"""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np

CULL_MARGIN_M = 0.1  # beyond each geom's bounding sphere: culling errs on the side of drawing
HIDDEN_GROUP = 5  # a geom group the options never show


def _gl_context(width: int, height: int):
    # Chosen here, not by `mujoco.GLContext`, which was bound when mujoco was
    # first imported: a program that imported mujoco before sim_server would
    # otherwise get GLFW, which needs a display.
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext(width, height)


class CameraRenderer:
    """Renders named cameras of one model; not thread-safe (one GL context)."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, geom_category: np.ndarray,
                 geom_instance: np.ndarray):
        self.model = model
        self.width = width
        self.height = height
        self._gl = _gl_context(width, height)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom + 50))
        self._seg_scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom + 50))
        self._seg_scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        self._seg_scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)
        self._seg = np.empty((height, width, 3), np.uint8)
        self._geom_category = geom_category
        self._geom_instance = geom_instance
        self._seg_lut: tuple[np.ndarray, np.ndarray] | None = None
        extent = model.stat.extent
        self._near = float(model.vis.map.znear * extent)
        self._far = float(model.vis.map.zfar * extent)
        self._group = model.geom_group.copy()
        self._shown = self._opt.geomgroup[self._group].astype(bool) & (model.geom_rgba[:, 3] > 0)
        self._cull: bool | None = None  # decided on the first frame (_scene_in_model_order)

    def _in_view(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """Geoms whose bounding sphere reaches into the camera's frustum; the
        others cannot put a fragment on the image. A draw call costs llvmpipe
        about 13 us even when nothing of it is seen, and a camera in a house
        sees a fraction of its geoms."""
        m = self.model
        tan_b = math.tan(math.radians(m.cam_fovy[camera_id]) / 2)
        tan_a = tan_b * self.width / self.height
        ca, sa = 1 / math.hypot(1, tan_a), tan_a / math.hypot(1, tan_a)
        cb, sb = 1 / math.hypot(1, tan_b), tan_b / math.hypot(1, tan_b)
        # Camera frame: x right, y up, looking down -z.
        local = (data.geom_xpos - data.cam_xpos[camera_id]) @ data.cam_xmat[camera_id].reshape(3, 3)
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        r = m.geom_rbound + CULL_MARGIN_M
        return ((z < r) & (x * ca + z * sa < r) & (-x * ca + z * sa < r) & (y * cb + z * sb < r)
                & (-y * cb + z * sb < r) | (m.geom_rbound == 0))

    def _scene_in_model_order(self) -> bool:
        # Culling renumbers the segmentation ids; they can be computed only
        # if the scene holds exactly the shown geoms, in model order.
        scn = self._seg_scene
        ids = [(scn.geoms[i].objtype, scn.geoms[i].objid) for i in range(scn.ngeom)]
        return ids == [(int(mujoco.mjtObj.mjOBJ_GEOM), int(g)) for g in np.flatnonzero(self._shown)]

    def _lookup(self) -> tuple[np.ndarray, np.ndarray]:
        # Segment ids index the scene's geoms, whose order depends only on the
        # model and the options, both fixed: build the table once.
        scn = self._seg_scene
        n = scn.ngeom
        if self._seg_lut is None or self._seg_lut[0].shape[0] != n + 1:
            cat = np.zeros(n + 1, np.uint8)
            inst = np.zeros(n + 1, np.uint16)
            for i in range(n):
                g = scn.geoms[i]
                if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.segid >= 0:
                    cat[g.segid + 1] = self._geom_category[g.objid]
                    inst[g.segid + 1] = self._geom_instance[g.objid]
            self._seg_lut = (cat, inst)
        return self._seg_lut

    def render(self, data: mujoco.MjData, camera_id: int, rgb: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8 HxWx3, or None without rgb; linear depth float32 metres;
        category uint8; instance uint16), all with row 0 at the top of the image."""
        self._gl.make_current()
        self._cam.fixedcamid = camera_id
        cat_all = mujoco.mjtCatBit.mjCAT_ALL
        seen = None
        if self._cull:
            seen = self._shown & self._in_view(data, camera_id)
            self.model.geom_group[:] = np.where(seen, self._group, HIDDEN_GROUP)
        if rgb:
            mujoco.mjv_updateScene(self.model, data, self._opt, self._pert, self._cam, cat_all, self._scene)
            mujoco.mjr_render(self._rect, self._scene, self._con)
            mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._con)
        mujoco.mjv_updateScene(self.model, data, self._opt, self._pert, self._cam, cat_all, self._seg_scene)
        mujoco.mjr_render(self._rect, self._seg_scene, self._con)
        mujoco.mjr_readPixels(self._seg, None if rgb else self._depth, self._rect, self._con)
        if seen is not None:
            self.model.geom_group[:] = self._group
        elif self._cull is None:
            self._cull = self._scene_in_model_order()
        colour = np.flipud(self._rgb).copy() if rgb else None
        # OpenGL's non-linear depth buffer to metres along the optical axis.
        zbuf = np.flipud(self._depth)
        depth = (self._near / (1.0 - zbuf * (1.0 - self._near / self._far))).astype(np.float32)
        seg = np.flipud(self._seg)
        seg32 = seg.astype(np.int32)
        segid = seg32[..., 0] | (seg32[..., 1] << 8) | (seg32[..., 2] << 16)
        if seen is not None:
            ids = np.flatnonzero(seen)
            cat_lut = np.concatenate([[0], self._geom_category[ids]]).astype(np.uint8)
            inst_lut = np.concatenate([[0], self._geom_instance[ids]]).astype(np.uint16)
        else:
            cat_lut, inst_lut = self._lookup()
        # take(clip) is clip-then-index in one pass, and faster than fancy indexing.
        return colour, depth, np.take(cat_lut, segid, mode="clip"), np.take(inst_lut, segid, mode="clip")

    def close(self) -> None:
        if self._gl is not None:
            self._con.free()
            self._gl.free()
            self._gl = None
