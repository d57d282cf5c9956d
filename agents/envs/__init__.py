"""The fuzzc benchmark environments, registered with Gymnasium under the `fuzzc/` namespace.

Importing this package only registers entry points: no environment module is imported until
`gymnasium.make` asks for it, and highway-env only when `fuzzc/Highway-v0` is made.
Time limits are handled by each environment (`max_steps`), which also puts the episode's
metrics in `info["metrics"]` on its last step, so no TimeLimit wrapper is registered.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from fuzzc.agents.envs.shifts import SHIFT_KINDS, ShiftSchedule
from fuzzc.environments import ACTIONS, ENV_IDS, FEATURES, METRICS

_ENTRY_POINTS: dict[str, tuple[str, dict[str, object]]] = {
    "fuzzc/DynamicNav-v0": ("fuzzc.agents.envs.navigation:DynamicNavEnv", {}),
    "fuzzc/ClusterAlloc-v0": ("fuzzc.agents.envs.cluster:ClusterAllocEnv", {}),
    "fuzzc/DriftCartPole-v0": ("fuzzc.agents.envs.cartpole:DriftCartPoleEnv", {}),
    "fuzzc/DriftCartPoleContinuous-v0": (
        "fuzzc.agents.envs.cartpole:DriftCartPoleEnv",
        {"continuous": True},
    ),
    "fuzzc/DriftPendulum-v0": ("fuzzc.agents.envs.pendulum:DriftPendulumEnv", {}),
    "fuzzc/LaneKeep-v0": ("fuzzc.agents.envs.steering:LaneKeepEnv", {}),
    "fuzzc/Highway-v0": ("fuzzc.agents.envs.highway:HighwayEnv", {}),
}

for _env_id, (_entry_point, _kwargs) in _ENTRY_POINTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, kwargs=_kwargs)

__all__ = ["ACTIONS", "ENV_IDS", "FEATURES", "METRICS", "SHIFT_KINDS", "ShiftSchedule"]
