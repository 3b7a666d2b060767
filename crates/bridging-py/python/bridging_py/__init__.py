"""The bridging task model (swarmctl's Rust crate ``bridging``) reached from Python.

- :class:`VecEnv`: many environments stepped in one call, graph observations as numpy arrays.
- :func:`parallel_env` (needs ``pettingzoo``): one environment as a PettingZoo ``ParallelEnv``.

Every step runs the Rust ``bridging::Env``; nothing here re-implements the dynamics.
"""

from ._core import DEGREE_CAP, FEATURE_NAMES, FEATURE_NAMES_V2, FEATURE_NAMES_V3, NODE_FEATURES, derive_seed
from .vector import Observation, StepResult, VecEnv

__all__ = ["DEGREE_CAP", "FEATURE_NAMES", "FEATURE_NAMES_V2", "FEATURE_NAMES_V3", "NODE_FEATURES", "Observation", "StepResult", "VecEnv", "derive_seed", "parallel_env"]


def parallel_env(**kwargs):
    """A PettingZoo ``ParallelEnv`` of one bridging episode (see :mod:`bridging_py.parallel`)."""
    from .parallel import BridgingParallelEnv

    return BridgingParallelEnv(**kwargs)
