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



def test_no_backend_names_the_debian_packages(monkeypatch):
    import pytest

    from sandbox import gl_backend

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl_backend, "_egl_available", lambda: False)
    monkeypatch.setattr(gl_backend, "_osmesa_available", lambda: False)
    with pytest.raises(gl_backend.RenderBackendError, match="libosmesa6") as err:
        gl_backend.choose_backend()
    assert "libegl1" in str(err.value)


def test_osmesa_is_the_fallback(monkeypatch):
    from sandbox import gl_backend

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)  # choose_backend sets both
    monkeypatch.setattr(gl_backend, "_egl_available", lambda: False)
    monkeypatch.setattr(gl_backend, "_osmesa_available", lambda: True)
    assert gl_backend.choose_backend() == "osmesa"
    # Register both for restoring: monkeypatch undoes in reverse, ending at the old values.
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setenv("PYOPENGL_PLATFORM", "osmesa")


_FRAME = """
import hashlib
import sandbox
from tasks.language_table.env import make_env
env = make_env("block4", "b2b")
obs, _ = env.reset(seed=0)
print(sandbox.GL_BACKEND, hashlib.sha256(obs["rgb"].tobytes()).hexdigest())
env.close()
"""


def test_osmesa_fallback_renders_the_same_frame_as_egl():
    """Both headless backends rasterise with llvmpipe: the frames must be bit-identical."""
    import pytest

    from sandbox.gl_backend import _osmesa_available

    if not _osmesa_available():
        pytest.skip("libOSMesa is not installed (apt-get install libosmesa6)")
    outs = {}
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend}
        env.pop("PYOPENGL_PLATFORM", None)
        out = subprocess.run([sys.executable, "-c", _FRAME], env=env, capture_output=True,
                             text=True, check=True)
        name, digest = out.stdout.split()
        assert name == backend
        outs[backend] = digest
    assert outs["egl"] == outs["osmesa"]


def test_probing_egl_does_not_break_live_renderers():
    """The probe shares the process's EGL display with MuJoCo: it must never terminate it."""
    from sandbox.gl_backend import _egl_available
    from tasks.language_table.env import make_env

    if os.environ.get("MUJOCO_GL") != "egl":
        return
    env = make_env("block4", "b2b", image_size=(32, 32))
    first, _ = env.reset(seed=0)
    _egl_available()
    again, _ = env.reset(seed=0)  # the existing context still renders
    other = make_env("block4", "b2b", image_size=(32, 32))  # and new ones can be made
    third, _ = other.reset(seed=0)
    assert (first["rgb"] == again["rgb"]).all() and (first["rgb"] == third["rgb"]).all()
