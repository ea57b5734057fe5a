"""Out-of-distribution testing: seeded perturbation factors at levels 0 to 3
(``gym.make(..., perturb={"lighting": 2})`` or a task name ``lt-block4-b2b@lighting=2``)."""

from sandbox.perturb.factor import (
                                    LEVELS,
                                    PerturbationError,
                                    check_levels,
                                    levels_text,
                                    parse_levels,
)
from sandbox.perturb.perturber import FACTORS, Perturber

__all__ = ["FACTORS", "LEVELS", "PerturbationError", "Perturber", "check_levels",
           "levels_text", "parse_levels"]
