"""The sandbox core: scenes, robots, IK control, rendering, environments, episodes, evaluation.

Importing the package picks the headless OpenGL backend (``MUJOCO_GL``) before mujoco loads.
"""

from sandbox.gl_backend import choose_backend

GL_BACKEND = choose_backend()

__all__ = ["GL_BACKEND"]
