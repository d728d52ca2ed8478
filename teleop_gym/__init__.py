# Package entry: version, and the registration loop of the environments (ENV_IDS).
"""teleop_gym: delayed bilateral teleoperation as a Gymnasium environment.

``import teleop_gym`` registers the environments listed in :data:`ENV_IDS`;
``gymnasium.make("teleop_gym:PredPDTeleop-v0")`` imports it for you.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

AGENT_DT = 0.01  # s, the default agent step of every registered id

# id -> (keyword defaults, episode length in s)
_VARIANTS = {
    "PredPDTeleop-v0": ({"scenario": "case1.1"}, 35.0),
    "PredPDTeleopContact-v0": ({"scenario": "case1.2"}, 42.0),
    "PredPDTeleop-Case1.1-v0": ({"scenario": "case1.1"}, 35.0),
    "PredPDTeleop-Case1.2-v0": ({"scenario": "case1.2"}, 42.0),
    "PredPDTeleop-Case2.1-v0": ({"scenario": "case2.1"}, 35.0),
    "PredPDTeleop-Case2.2-v0": ({"scenario": "case2.2"}, 42.0),
    "PredPDTeleopReach-v0": ({"scenario": "reach", "role": "operator"}, 10.0),
    "PredPDTeleopPress-v0": ({"scenario": "press", "role": "operator"}, 15.0),
}

ENV_IDS = tuple(_VARIANTS)

for _env_id, (_kwargs, _seconds) in _VARIANTS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="teleop_gym.env:PredPDTeleopEnv",
            vector_entry_point="teleop_gym.vector:TeleopVectorEnv",
            kwargs=_kwargs,
            max_episode_steps=int(round(_seconds / AGENT_DT)),
        )

__all__ = ["ENV_IDS", "__version__"]
