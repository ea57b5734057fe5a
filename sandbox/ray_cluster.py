"""Ray, the scale-out engine: joining a cluster (or starting a private one on this machine),
the environment and resources every task runs with, and how many tasks the cluster runs at
once. Evaluation (``sandbox.evaluate_ray``) and dataset generation (``sandbox.dataset``) both
go through it.

Ray is an optional dependency, the ``ray`` extra (``pip install 'slotdit-sandbox[ray]'``).
Addresses, as ``ray.init`` takes them: ``local`` starts a Ray instance on this machine for the
run and stops it after; ``auto`` joins the cluster that ``ray start`` runs on this machine (or
the one ``RAY_ADDRESS`` names); ``HOST:PORT`` joins that cluster's head. Where this process is
already connected (``ray.init`` in a notebook or a test), that connection is used and left
open.

Every task gets the rendering and thread settings of a local worker in its runtime
environment (one llvmpipe thread; OpenMP threads = its CPUs), the driver's ``MUJOCO_GL``, and
every ``SANDBOX_*`` variable of the driver, so a cluster's workers run as a local pool does.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

RAY_EXTRA = "pip install 'slotdit-sandbox[ray]'"
DEFAULT_RETRIES = 3
"""How often a task whose worker process died (killed, out of memory, node lost) is run
again before the run stops; a task that raises is not run again."""

FORWARDED_VARIABLES = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "EGL_DEVICE_ID")
FORWARDED_PREFIX = "SANDBOX_"


class RayUnavailableError(RuntimeError):
    """Ray is not installed, or the cluster cannot run a task of the resources asked for."""


@dataclass(frozen=True)
class RayResources:
    """Where tasks run and what each asks for."""

    address: str = "local"
    cpus_per_task: float = 1.0
    gpus_per_task: float = 0.0
    retries: int = DEFAULT_RETRIES

    def __post_init__(self) -> None:
        if not self.address:
            raise ValueError("the Ray address is empty; give 'local', 'auto' or HOST:PORT")
        if not self.cpus_per_task > 0:
            raise ValueError(f"CPUs per Ray task must be positive, got {self.cpus_per_task}")
        if self.gpus_per_task < 0:
            raise ValueError(f"GPUs per Ray task must be 0 or more, got {self.gpus_per_task}")
        if self.retries < 0:
            raise ValueError(f"Ray retries must be 0 or more, got {self.retries}")

    def env_vars(self) -> dict[str, str]:
        """The runtime environment's variables for every task."""
        values = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": str(max(1, int(self.cpus_per_task)))}
        values.update({k: v for k, v in os.environ.items()
                       if k in FORWARDED_VARIABLES or k.startswith(FORWARDED_PREFIX)})
        return values

    def options(self) -> dict[str, Any]:
        """``.options(...)`` of a remote function or actor class: resources and environment."""
        return {"num_cpus": self.cpus_per_task, "num_gpus": self.gpus_per_task,
                "runtime_env": {"env_vars": self.env_vars()}}

    def record(self) -> dict[str, Any]:
        """What a run's metadata says of where it ran."""
        return {"address": self.address, "cpus_per_task": self.cpus_per_task,
                "gpus_per_task": self.gpus_per_task, "retries": self.retries}


def import_ray():
    """The ``ray`` module, or ``RayUnavailableError`` saying how to install it."""
    try:
        import ray  # an optional dependency (the "ray" extra): imported only when asked for
    except ImportError as err:
        raise RayUnavailableError(f"--ray needs Ray, which is not installed: {RAY_EXTRA}"
                                  ) from err
    return ray


@contextlib.contextmanager
def connected(resources: RayResources) -> Iterator[Any]:
    """The ``ray`` module, connected to ``resources.address`` for the block (disconnected
    after, unless this process was connected before)."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    ray.init(address=resources.address, include_dashboard=False, log_to_driver=False,
             logging_level="WARNING")
    try:
        yield ray
    finally:
        ray.shutdown()


def capacity(ray, resources: RayResources) -> int:
    """How many tasks of ``resources`` the cluster runs at once (its CPUs, and its GPUs where
    tasks ask for them); ``RayUnavailableError`` where not even one fits."""
    total = ray.cluster_resources()
    cpus, gpus = float(total.get("CPU", 0.0)), float(total.get("GPU", 0.0))
    n = math.floor(cpus / resources.cpus_per_task + 1e-9)
    if resources.gpus_per_task > 0:
        n = min(n, math.floor(gpus / resources.gpus_per_task + 1e-9))
    if n < 1:
        raise RayUnavailableError(
            f"the Ray cluster has {cpus:g} CPUs and {gpus:g} GPUs; a task asks for "
            f"{resources.cpus_per_task:g} CPUs and {resources.gpus_per_task:g} GPUs: lower "
            f"--ray-cpus-per-task / --ray-gpus-per-task or add nodes")
    return n


def progress_queue():
    """A queue (a Ray actor that takes no CPU) for the tasks' progress reports, on the cluster
    this process is connected to."""
    from ray.util.queue import Queue  # the optional dependency, once connected()

    return Queue(actor_options={"num_cpus": 0})
