"""A lean MuJoCo offscreen view for sensors: fixed camera, preallocated buffers, culling.

``mujoco.Renderer`` flips every image in place and linearises depth through float64
temporaries; a sensor that remaps or post-processes the image anyway can take the raw,
bottom-up OpenGL rows instead. :class:`OffscreenView` renders one fixed MJCF camera into a
preallocated uint8 RGB or float32 depth buffer whose row 0 is the *bottom* of the image.

Culling: ``hidden`` (a per-model-geom bool mask, e.g. the vehicle's own parts the camera can
never see) and an optional view frustum drop geoms from the scene before drawing. On Mesa's
software renderer the vertex work of every drawn geom (about 20 us for a 28-slice cylinder)
is a large part of a sensor frame, and culled geoms are outside the view, so the image does
not change. A culled scene entry is given type ``mjGEOM_NONE``, which ``mjr_render`` skips.
"""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
from mujoco import gl_context  # noqa: E402


def rigid_root(model: mujoco.MjModel, body: int) -> int:
    """The body's nearest ancestor (itself included) with a joint or the world as parent."""
    while body != 0 and model.body_jntnum[body] == 0 and model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return int(body)


def rigid_with(model: mujoco.MjModel, body: int) -> np.ndarray:
    """(ngeom,) bool: geoms that move rigidly with ``body`` (no joint and no mocap between)."""
    root = rigid_root(model, body)
    roots = np.array([rigid_root(model, int(b)) for b in model.geom_bodyid])
    return (roots == root) & (model.body_mocapid[model.geom_bodyid] < 0)


def depth_tessellation(model: mujoco.MjModel, focal_px: float, near_m: float,
                       tolerance_px: float = 0.25) -> tuple[int, int, int]:
    """(numslices, numstacks, numquads) for a depth-only view (no lighting).

    Without lighting, subdividing flat faces changes nothing: one quad per box face and two
    stacks along a cylinder give the same depth (to float rounding). Curved outlines keep a
    chord error below ``tolerance_px`` at ``near_m``: n >= pi / acos(1 - e / R) for the largest
    radius R of the round geoms (for stacks: spheres, capsules, ellipsoids only),
    e = tolerance_px near_m / focal_px. Never more than the model's own values.
    """
    q = model.vis.quality
    e = tolerance_px * near_m / focal_px
    types = model.geom_type
    g = mujoco.mjtGeom
    # radius of spheres, capsules and cylinders; the largest semi-axis of ellipsoids
    radius = np.where(types == g.mjGEOM_ELLIPSOID, model.geom_size.max(axis=1),
                      model.geom_size[:, 0])

    def needed(mask: np.ndarray, have: int) -> int:
        r = float(radius[mask].max()) if mask.any() else 0.0
        if r <= e:
            return min(have, 4)
        return min(have, max(4, math.ceil(math.pi / math.acos(1.0 - e / r))))

    round_all = np.isin(types, [g.mjGEOM_SPHERE, g.mjGEOM_CAPSULE, g.mjGEOM_ELLIPSOID,
                                g.mjGEOM_CYLINDER])
    round_stacked = round_all & (types != g.mjGEOM_CYLINDER)
    slices = needed(round_all, int(q.numslices))
    stacks = max(2, needed(round_stacked, int(q.numstacks)))
    return slices, min(stacks, int(q.numstacks)), 1


class OffscreenView:
    """Renders MJCF camera ``cam_id`` at ``width`` x ``height`` (raw bottom-up rows).

    ``depth``: read the linear planar depth in metres (float32) instead of RGB.
    ``offsamples`` sets the multisampling of this view's framebuffer only, and ``tessellation``
    (numslices, numstacks, numquads) the built-in meshes of this view's context only.
    """

    def __init__(self, model: mujoco.MjModel, cam_id: int, width: int, height: int, *,
                 depth: bool = False, offsamples: int | None = None,
                 tessellation: tuple[int, int, int] | None = None,
                 scene_option: mujoco.MjvOption | None = None,
                 flags: dict[int, bool] | None = None) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        self.depth = depth
        self.option = scene_option or mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = cam_id
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom + 100))
        for flag, value in (flags or {}).items():
            self.scene.flags[flag] = value
        self._geoms = self.scene.geoms  # the tuple of views is built once
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)
        # the context takes its buffer size, samples and meshes from the model when it is made:
        # set them for this view only, then restore the model
        vis = model.vis
        quality = vis.quality
        saved = (vis.global_.offwidth, vis.global_.offheight, quality.offsamples,
                 quality.numslices, quality.numstacks, quality.numquads)
        vis.global_.offwidth = max(saved[0], self.width)
        vis.global_.offheight = max(saved[1], self.height)
        if offsamples is not None:
            quality.offsamples = offsamples
        if tessellation is not None:
            quality.numslices, quality.numstacks, quality.numquads = tessellation
        self._gl = gl_context.GLContext(self.width, self.height)
        self._gl.make_current()
        try:
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        finally:
            (vis.global_.offwidth, vis.global_.offheight, quality.offsamples,
             quality.numslices, quality.numstacks, quality.numquads) = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        if depth:
            self.buffer = np.empty((self.height, self.width), np.float32)
        else:
            self.buffer = np.empty((self.height, self.width, 3), np.uint8)
        self.hidden = np.zeros(model.ngeom, bool)
        self.culled_last = 0

    def update(self, data: mujoco.MjData, frustum: tuple[float, float, float] | None = None,
               cull: np.ndarray | None = None) -> None:
        """Build the scene; ``frustum`` = (near_m, tan_half_x, tan_half_y) sets a centred one.

        ``cull`` (ngeom,) bool drops more geoms this frame, on top of :attr:`hidden`.
        """
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        if frustum is not None:
            near, tan_x, tan_y = frustum
            for cam in self.scene.camera:
                cam.frustum_near = near
                cam.frustum_center = 0.0
                cam.frustum_width = near * tan_x
                cam.frustum_top = near * tan_y
                cam.frustum_bottom = -near * tan_y
                cam.orthographic = 0
        drop = self.hidden if cull is None else self.hidden | cull
        self.culled_last = 0
        if drop.any():
            geom_type = mujoco.mjtObj.mjOBJ_GEOM
            none = mujoco.mjtGeom.mjGEOM_NONE
            for g in self._geoms[: self.scene.ngeom]:
                if g.objtype == geom_type and drop[g.objid]:
                    g.type = none
                    self.culled_last += 1

    def render(self, linear: bool = True) -> np.ndarray:
        """Draw the scene into :attr:`buffer` (row 0 = image bottom) and return it.

        Depth views: metres when ``linear``, else the raw reversed-Z buffer ``w`` with
        ``z = b / (w + a)``, (a, b) = :meth:`depth_coefficients`.
        """
        self._gl.make_current()
        mujoco.mjr_render(self.rect, self.scene, self._context)
        if self.depth:
            mujoco.mjr_readPixels(None, self.buffer, self.rect, self._context)
            if linear:
                a, b = self.depth_coefficients()
                self.buffer += a
                np.divide(b, self.buffer, out=self.buffer)
        else:
            mujoco.mjr_readPixels(self.buffer, None, self.rect, self._context)
        return self.buffer

    def depth_coefficients(self) -> tuple[np.float32, np.float32]:
        """(a, b) of the reversed-Z buffer (mjDEPTH_ZEROFAR): planar depth z = b / (w + a).

        Evaluated in float32, as OpenGL's projection is: the depth keeps a relative error near
        1e-7 (sub-micrometre at a Kinect's range), like ``mujoco.Renderer``'s float64 path.
        """
        extent = self.model.stat.extent
        near = np.float32(self.model.vis.map.znear * extent)
        far = np.float32(self.model.vis.map.zfar * extent)
        a = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        b = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        return a, b

    def set_mipmap_filter(self, nearest_level: bool) -> None:
        """Texture minification: trilinear (MuJoCo's default) or bilinear in the nearest mip
        level (about half the texel reads; a visible step where the level changes)."""
        from OpenGL import GL  # PyOpenGL, which mujoco's EGL backend already uses

        mode = GL.GL_LINEAR_MIPMAP_NEAREST if nearest_level else GL.GL_LINEAR_MIPMAP_LINEAR
        self._gl.make_current()
        flat = int(mujoco.mjtTexture.mjTEXTURE_2D)
        for i in range(self._context.ntexture):
            is_2d = int(self._context.textureType[i]) == flat
            target = GL.GL_TEXTURE_2D if is_2d else GL.GL_TEXTURE_CUBE_MAP
            GL.glBindTexture(target, int(self._context.texture[i]))
            GL.glTexParameteri(target, GL.GL_TEXTURE_MIN_FILTER, mode)
            GL.glBindTexture(target, 0)

    def frustum_cull(self, data: mujoco.MjData, cam_id: int, near: float, tan_x: float,
                     tan_y: float) -> np.ndarray:
        """(ngeom,) bool: geoms whose bounding sphere lies outside the camera's pyramid.

        Planes and other unbounded geoms (rbound 0) are never culled.
        """
        R_CamtoW = data.cam_xmat[cam_id].reshape(3, 3)
        p = (data.geom_xpos - data.cam_xpos[cam_id]) @ R_CamtoW
        fwd = -p[:, 2]  # MuJoCo cameras look along -z
        radius = self.model.geom_rbound
        out = fwd < near - radius
        for tan, coord in ((tan_x, p[:, 0]), (tan_x, -p[:, 0]), (tan_y, p[:, 1]),
                           (tan_y, -p[:, 1])):
            out |= (coord - tan * fwd) > radius * np.sqrt(1.0 + tan * tan)
        return out & (radius > 0)

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
            self._gl.free()
