"""What each fuzzc environment exposes to fuzzy rules, without importing any environment.

The environments themselves live in `fuzzc.agents.envs`, a stage above; this table sits with the
shared vocabulary because the checker, a stage below them, reads it.

The checker validates `from <feature>` and `to action N` bindings against these tables, so this
module imports neither gymnasium nor numpy. Every environment's `feature_names` equals its
`FEATURES` entry and every `info["features"]` dict has exactly these keys.
"""

from __future__ import annotations

_CARTPOLE_FEATURES = ("pole_angle", "angular_velocity", "cart_position", "cart_velocity")

# env id -> named features (the fuzzy rules' inputs read these from info["features"]).
FEATURES: dict[str, tuple[str, ...]] = {
    # metres, radians (goal bearing minus heading, in [-pi, pi]), metres to the nearest
    # obstacle's surface (capped at the sensor range), radians, metres per second.
    "fuzzc/DynamicNav-v0": (
        "goal_distance",
        "heading_error",
        "obstacle_distance",
        "obstacle_bearing",
        "speed",
    ),
    # offered load over capacity (above 1 means overload), requests waiting, relative change of
    # the arrival rate over the last 15 minutes, mean response time in ms, servers switched on.
    "fuzzc/ClusterAlloc-v0": (
        "utilisation",
        "queue_length",
        "demand_trend",
        "latency",
        "active_servers",
    ),
    # radians (0 upright), rad/s, metres from the centre, m/s.
    "fuzzc/DriftCartPole-v0": _CARTPOLE_FEATURES,
    "fuzzc/DriftCartPoleContinuous-v0": _CARTPOLE_FEATURES,
    # radians in [-pi, pi] (0 upright), rad/s, mechanical energy over the energy of resting
    # upright (1 upright at rest, -1 hanging at rest), from the nominal mass and length: what a
    # swing-up controller pumps towards, as a sensor that does not know the drift would see it.
    "fuzzc/DriftPendulum-v0": ("angle", "angular_velocity", "energy"),
    # metres from the lane centre (left positive), radians relative to the lane, m/s, rad/s,
    # road curvature in 1/m (left positive).
    "fuzzc/LaneKeep-v0": (
        "lateral_offset",
        "heading_error",
        "lateral_velocity",
        "yaw_rate",
        "curvature",
    ),
    # metres to the vehicle ahead in the ego lane (capped), m/s (front vehicle's speed minus the
    # ego speed: negative means closing in), metres from the lane centre, radians relative to the
    # lane, m/s.
    "fuzzc/Highway-v0": ("front_gap", "relative_speed", "lane_offset", "heading", "speed"),
}

# env id -> action dimension names; `to action N` binds an output to dimension N.
# Continuous actions are Box(-1, 1) per dimension unless noted; DriftCartPole-v0 is Discrete(2),
# its one dimension `push` is rounded (0 pushes left, 1 pushes right). ClusterAlloc's `shed`
# lies in [0, 1].
ACTIONS: dict[str, tuple[str, ...]] = {
    "fuzzc/DynamicNav-v0": ("acceleration", "turn_rate"),
    "fuzzc/ClusterAlloc-v0": ("scale", "shed"),
    "fuzzc/DriftCartPole-v0": ("push",),
    "fuzzc/DriftCartPoleContinuous-v0": ("force",),
    "fuzzc/DriftPendulum-v0": ("torque",),
    "fuzzc/LaneKeep-v0": ("steering",),
    "fuzzc/Highway-v0": ("acceleration", "steering"),
}

_CONTROL_METRICS = ("return", "failure", "length", "recovery_steps")

# env id -> episode metrics, found in info["metrics"] on the step that ends an episode.
METRICS: dict[str, tuple[str, ...]] = {
    "fuzzc/DynamicNav-v0": ("return", "success", "collision", "time_to_goal_s", "length"),
    "fuzzc/ClusterAlloc-v0": (
        "return",
        "sla_violation_rate",
        "avg_latency_ms",
        "energy_cost",
        "shed_rate",
        "length",
    ),
    "fuzzc/DriftCartPole-v0": _CONTROL_METRICS,
    "fuzzc/DriftCartPoleContinuous-v0": _CONTROL_METRICS,
    "fuzzc/DriftPendulum-v0": ("return", "failure", "upright_fraction", "recovery_steps", "length"),
    "fuzzc/LaneKeep-v0": ("return", "failure", "mean_abs_offset", "recovery_steps", "length"),
    "fuzzc/Highway-v0": ("return", "crash", "mean_speed", "length"),
}

ENV_IDS: tuple[str, ...] = tuple(FEATURES)
