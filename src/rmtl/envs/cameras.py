"""The camera bank and the multi-view renderer.

Cameras are MuJoCo *free* cameras given by (azimuth, elevation, distance, lookat), as in the paper;
each task names its bank (``rmtl.tasks``; the Fetch tasks share the paper's six views).
:class:`MultiViewRenderer` draws every configured view of one MuJoCo model into a single offscreen
buffer (one viewport per view, laid out in a grid) and reads it back with one ``glReadPixels``:
on software GL (Mesa llvmpipe under EGL) the per-call overhead of reading back each view separately
and multisample resolving dominate, so anti-aliasing is off and the readback is done once.
``bench/render.py`` measures this against the plain path (gymnasium's ``env.render()`` per camera).
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import sys
import weakref

import numpy as np

from rmtl.errors import RenderError
from rmtl.tasks.vocab import CameraSpec  # (re-exported: the old name)

# Renderers still open at interpreter exit are closed before module teardown: freed later by the
# garbage collector, their EGL contexts raise noisy errors once the EGL bindings are gone.
_LIVE_RENDERERS: weakref.WeakSet = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _close_live_renderers() -> None:
    for r in list(_LIVE_RENDERERS):
        with contextlib.suppress(Exception):
            r.close()


def ensure_gl_backend() -> None:
    """Default ``MUJOCO_GL`` to EGL (headless) unless the user chose one; import mujoco.

    MuJoCo loads its GL backend on import, so a bad or unusable ``MUJOCO_GL`` fails there, deep
    inside gymnasium-robotics' imports; this turns that into one line with the fix.
    """
    if not os.environ.get("MUJOCO_GL", "").strip():  # unset or empty ("MUJOCO_GL=")
        os.environ["MUJOCO_GL"] = "egl"
    if "mujoco" in sys.modules:
        return
    try:
        import mujoco  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any failure here is the GL backend
        backend = os.environ.get("MUJOCO_GL")
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise RenderError(
            f"MuJoCo could not load its GL backend (MUJOCO_GL={backend}): {reason[:200]}; "
            "use MUJOCO_GL=egl (headless; osmesa does not work as installed here) and make sure "
            "EGL is installed (apt-get install libegl1 libgl1-mesa-dri)"
        ) from exc


TORCH_FREE_PROCESS = False
"""Set by :func:`rmtl.envs.worker.worker`: this process will not import torch."""


def _load_triton_before_gl() -> None:
    """Import triton (if installed) before the first GL context of this process.

    triton links its own LLVM. Mesa's llvmpipe (software GL) loads the system LLVM into the
    process with global symbols; importing triton after that -- which any later ``import
    torchvision``/``open_clip`` does, through torch's compiler stack -- segfaults. In the other
    order both coexist. Costs ~0.3 s once per rendering process.

    Skipped in rmtl's env workers (:mod:`rmtl.envs.worker`), which never import torch, as long as
    nothing has imported torch there when the first context is made: triton is ~100 MB of each
    worker's memory.
    """
    import importlib.util

    if TORCH_FREE_PROCESS and "torch" not in sys.modules:
        return
    if "triton" not in sys.modules and importlib.util.find_spec("triton") is not None:
        with contextlib.suppress(Exception):
            import triton  # noqa: F401


def _gl_context(cls, width: int, height: int):
    """``cls(width, height)``; a context whose construction failed is made inert, so that its
    ``__del__`` (which frees what was never made, e.g. with MUJOCO_GL=osmesa and no libOSMesa)
    does not print a second traceback after the one-line error."""
    ctx = cls.__new__(cls)
    try:
        ctx.__init__(width, height)
    except BaseException:
        ctx.__class__ = type(f"Failed{cls.__name__}", (cls,), {"__del__": lambda self: None})
        raise
    return ctx


def grid_shape(n_views: int) -> tuple[int, int]:
    """Rows and columns of the viewport grid for ``n_views`` views (as square as possible)."""
    cols = math.ceil(math.sqrt(n_views))
    rows = math.ceil(n_views / cols)
    return rows, cols


def apply_camera(cam, spec: CameraSpec) -> None:
    """Set a ``mujoco.MjvCamera`` to the free camera ``spec``."""
    import mujoco

    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth = spec.azimuth
    cam.elevation = spec.elevation
    cam.distance = spec.distance
    cam.lookat[:] = spec.lookat


def prepare_model_for_rendering(model, cameras: list[CameraSpec], width: int, height: int) -> None:
    """Size the offscreen buffer for the view grid and turn multisampling off.

    Must be called before any GL context for ``model`` is made: MuJoCo allocates the offscreen
    framebuffer from these fields when the ``MjrContext`` is created.
    """
    rows, cols = grid_shape(len(cameras))
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), cols * width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), rows * height)
    # Multisample anti-aliasing roughly doubles software-GL render time and does not help a VLM
    # that sees 224-448 px inputs.
    model.vis.quality.offsamples = 0


class MultiViewRenderer:
    """Renders all views of one MuJoCo model into a ``(V, H, W, 3)`` uint8 array.

    One GL context per renderer, made current before every draw (another renderer in the same
    process, or a closed one, may have changed the current context); the scene geometry is built
    once per frame and only the camera (and the camera-attached headlight) changes between views.

    Args:
        model: ``mujoco.MjModel`` (call :func:`prepare_model_for_rendering` first, or let this do it
            when no context exists yet).
        data: ``mujoco.MjData`` to render.
        cameras: Views to draw, in output order.
        width: Per-view width in pixels.
        height: Per-view height in pixels.
        check_blank: Raise :class:`RenderError` if a frame comes back a single flat colour (the
            symptom of a lost GL context).
    """

    def __init__(
        self,
        model,
        data,
        cameras: list[CameraSpec],
        width: int,
        height: int,
        check_blank: bool = True,
    ):
        if not cameras:
            raise ValueError("MultiViewRenderer needs at least one camera")
        ensure_gl_backend()
        _load_triton_before_gl()
        import mujoco

        self._mujoco = mujoco
        self.model, self.data = model, data
        self.cameras = list(cameras)
        self.width, self.height = int(width), int(height)
        self.check_blank = check_blank
        self.rows, self.cols = grid_shape(len(cameras))
        prepare_model_for_rendering(model, self.cameras, self.width, self.height)
        buf_w, buf_h = self.cols * self.width, self.rows * self.height
        self._egl = None
        if os.environ.get("MUJOCO_GL", "").lower() == "egl":
            from mujoco.egl import egl_ext

            self._egl = egl_ext
        try:
            self._gl = _gl_context(mujoco.GLContext, buf_w, buf_h)
            self._make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as exc:  # noqa: BLE001 - any GL failure is the same user problem
            backend = os.environ.get("MUJOCO_GL", "<unset>")
            raise RenderError(
                f"could not create an offscreen GL context (MUJOCO_GL={backend}): {exc}; "
                "export MUJOCO_GL=egl before Python starts (or import rmtl before mujoco) and make "
                "sure EGL is installed (apt-get install libegl1 libgl1-mesa-dri)"
            ) from exc
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._cams = []
        for spec in self.cameras:
            cam = mujoco.MjvCamera()
            apply_camera(cam, spec)
            self._cams.append(cam)
        self._viewports = []
        for i in range(len(self.cameras)):
            r, c = divmod(i, self.cols)
            # OpenGL's origin is bottom-left; row 0 of the grid is drawn at the top.
            bottom = (self.rows - 1 - r) * self.height
            self._viewports.append(mujoco.MjrRect(c * self.width, bottom, self.width, self.height))
        self._full = mujoco.MjrRect(0, 0, buf_w, buf_h)
        self._buf = np.empty((buf_h, buf_w, 3), dtype=np.uint8)
        self._closed = False
        _LIVE_RENDERERS.add(self)
        global _ATEXIT_REGISTERED
        if not _ATEXIT_REGISTERED:
            # after mujoco's own eglTerminate hook (registered with the first context), so that
            # this runs first (atexit is last-in, first-out)
            atexit.register(_close_live_renderers)
            _ATEXIT_REGISTERED = True

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def render(self, out: np.ndarray | None = None) -> np.ndarray:
        """Draw every view of the current ``data`` state.

        Args:
            out: Optional preallocated ``(V, H, W, 3)`` uint8 array to fill.

        Returns:
            The frames, view-major, top row first (ready for a VLM).
        """
        if self._closed:
            raise RenderError("render() called after close()")
        mj = self._mujoco
        self._make_current()
        mj.mjr_setBuffer(mj.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        catmask = mj.mjtCatBit.mjCAT_ALL
        mj.mjv_updateScene(
            self.model, self.data, self._opt, self._pert, self._cams[0], catmask, self._scene
        )
        for i, (cam, rect) in enumerate(zip(self._cams, self._viewports)):
            if i > 0:
                # Geometry is shared by all views: only the camera needs recomputing -- and the
                # lights, because the headlight moves with the camera.
                mj.mjv_updateCamera(self.model, self.data, cam, self._scene)
                mj.mjv_makeLights(self.model, self.data, self._scene)
            mj.mjr_render(rect, self._scene, self._ctx)
        # A readback that silently fails leaves the buffer as it was: the previous step's frames.
        # Zeroing it first turns that into a black frame, which check_not_blank catches.
        self._buf.fill(0)
        mj.mjr_readPixels(self._buf, None, self._full, self._ctx)
        V, H, W = self.n_views, self.height, self.width
        if out is None:
            out = np.empty((V, H, W, 3), dtype=np.uint8)
        flipped = self._buf[::-1]
        for i in range(V):
            r, c = divmod(i, self.cols)
            out[i] = flipped[r * H : (r + 1) * H, c * W : (c + 1) * W]
        if self.check_blank:
            check_not_blank(out)
        return out

    def _make_current(self) -> None:
        if self._egl is not None:
            # Freeing any EGL context (ours, another env's, gymnasium's viewer) calls
            # eglReleaseThread, which resets this thread's bound API to OpenGL ES; eglMakeCurrent
            # then binds our desktop-GL context to the wrong API and every draw and readback is a
            # silent no-op (stale frames, not blank ones). Re-bind the API before each frame.
            self._egl.eglBindAPI(self._egl.EGL_OPENGL_API)
        self._gl.make_current()

    def close(self) -> None:
        """Free the GL resources. Other renderers keep working (they re-bind their own context)."""
        if self._closed:
            return
        self._closed = True
        try:
            # mjr_freeContext deletes GL objects *in the current context*: make it ours, or the
            # framebuffer of whichever renderer is current (same object ids) is deleted instead.
            self._make_current()
            self._ctx.free()
        finally:
            self._gl.free()

    def __del__(self):  # best effort; explicit close() is preferred
        with contextlib.suppress(Exception):
            self.close()


def check_not_blank(frames: np.ndarray) -> None:
    """Raise :class:`RenderError` if any view is one flat colour.

    A flat frame is what a lost or unbound GL context returns (black), and a VLM would happily
    score it. Checked on a 1-in-8 pixel subsample to keep it off the hot path.
    """
    sub = frames[:, ::8, ::8].reshape(frames.shape[0], -1)
    flat = sub.max(axis=1) == sub.min(axis=1)
    if flat.any():
        bad = np.flatnonzero(flat).tolist()
        raise RenderError(
            f"blank frame(s) in view(s) {bad}: the GL context was lost or never bound; "
            "check MUJOCO_GL (egl is the supported headless backend)"
        )
