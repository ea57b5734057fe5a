import os
import subprocess
import sys

from sandbox.gl_backend import _egl_available


def test_backend_respects_and_validates_mujoco_gl():
    env = {**os.environ, "MUJOCO_GL": "vulkan"}
    out = subprocess.run([sys.executable, "-c", "import sandbox"], env=env,
                         capture_output=True, text=True)
    assert out.returncode != 0 and "valid: egl, osmesa, glfw" in out.stderr


def test_unset_mujoco_gl_picks_egl_here():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", "import sandbox; print(sandbox.GL_BACKEND)"],
                         env=env, capture_output=True, text=True, check=True)
    expected = "egl" if _egl_available() else "osmesa"
    assert out.stdout.strip() == expected

