"""Choose MuJoCo's headless OpenGL backend before mujoco is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import. We default to EGL (Mesa's software EGL device on
CPU machines, the GPU's device where there is one) and fall back to OSMesa when no EGL display
can be initialised. The probe uses ctypes only, so it does not load PyOpenGL or touch mujoco.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_EGL_PLATFORM_DEVICE_EXT = 0x313F
BACKENDS = ("egl", "osmesa", "glfw")
MUJOCO_IMPORTED_FIRST = False


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend can start on this machine."""


def _egl_available() -> bool:
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError:
        return False
    get_proc = egl.eglGetProcAddress
    get_proc.restype = ctypes.c_void_p
    get_proc.argtypes = [ctypes.c_char_p]
    query_ptr = get_proc(b"eglQueryDevicesEXT")
    display_ptr = get_proc(b"eglGetPlatformDisplayEXT")
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    egl.eglInitialize.restype = ctypes.c_uint
    if not query_ptr or not display_ptr:
        return False
    query = ctypes.CFUNCTYPE(
        ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)
    )(query_ptr)
    get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(
        display_ptr
    )
    devices = (ctypes.c_void_p * 8)()
    count = ctypes.c_int(0)
    if not query(8, devices, ctypes.byref(count)) or count.value == 0:
        return False
    index = int(os.environ.get("MUJOCO_EGL_DEVICE_ID", "0"))
    if not 0 <= index < count.value:
        return False
    display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[index], None)
    if not display:
        return False
    # No eglTerminate: a device display is one per process, shared with MuJoCo's own EGL
    # context, and terminating it would invalidate every renderer already made.
    return bool(egl.eglInitialize(display, None, None))


def _osmesa_available() -> bool:
    name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def choose_backend() -> str:
    """Set ``MUJOCO_GL`` (egl, else osmesa) unless the user set it, and return it.

    Child processes inherit the choice through the environment, so the probe runs once.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if not chosen and "mujoco" in sys.modules:
        # mujoco already picked its platform (GLFW without MUJOCO_GL): too late to choose.
        global MUJOCO_IMPORTED_FIRST
        MUJOCO_IMPORTED_FIRST = True
    if chosen:
        if chosen not in BACKENDS:
            raise RenderBackendError(
                f"MUJOCO_GL={chosen!r} is not a known backend; valid: {', '.join(BACKENDS)}"
            )
        return chosen
    if _egl_available():
        chosen = "egl"
    elif _osmesa_available():
        chosen = "osmesa"
    else:
        raise RenderBackendError(
            "No headless OpenGL backend could start. Install Mesa's EGL "
            "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1) "
            "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL."
        )
    os.environ["MUJOCO_GL"] = chosen
    if os.environ.get("PYOPENGL_PLATFORM") not in (None, chosen):
        os.environ["PYOPENGL_PLATFORM"] = chosen
    return chosen
