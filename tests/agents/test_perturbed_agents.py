"""The agents on perturbed tasks (sandbox.perturb): the GT-slots agents' shadow env, which
looks ahead with the oracle, runs under the same perturbations as the episode, drawn alike."""

from __future__ import annotations

import numpy as np

import sandbox  # noqa: F401  (the GL backend before mujoco renders)
from sandbox.registry import get_task, make_agent

TASK = "lt-block4-b2b@block_mass=2+camera_pose=2"


def test_the_gt_slots_shadow_runs_under_the_episodes_perturbations():
    spec = get_task(TASK)
    env = spec.make_env(image_size=None)
    agent = make_agent("gt-slots-state", spec, env, 0, {})
    obs, info = env.reset(seed=5)
    agent.reset(obs, info)
    assert agent.shadow.perturb == env.unwrapped.perturb == {"block_mass": 2, "camera_pose": 2}
    assert agent.shadow.perturber.record == info["perturbation"]      # the same draws
    np.testing.assert_array_equal(agent.shadow.model.body_mass, env.unwrapped.model.body_mass)
    for _ in range(3):
        obs, *_ = env.step(agent.act(obs))
    agent.close()
