"""The benchmark's driving scenarios as Gymnasium environments (highway-env world, our renderer).

Importing this module registers ``cogreward/EmergencyBraking-v0`` and ``cogreward/LeftTurn-v0``;
without importing it first, ``gymnasium.make("rl_demo.envs:cogreward/LeftTurn-v0")`` imports it.
"""

from gymnasium.envs.registration import register, registry

from .braking import BRAKING_MAPS, BrakingConfig, EmergencyBrakingEnv
from .leftturn import LEFTTURN_MAPS, LeftTurnConfig, LeftTurnEnv

__all__ = [
    "BRAKING_MAPS",
    "LEFTTURN_MAPS",
    "BrakingConfig",
    "EmergencyBrakingEnv",
    "LeftTurnConfig",
    "LeftTurnEnv",
]

if "cogreward/EmergencyBraking-v0" not in registry:
    register(
        id="cogreward/EmergencyBraking-v0", entry_point="rl_demo.envs.braking:EmergencyBrakingEnv"
    )
if "cogreward/LeftTurn-v0" not in registry:
    register(id="cogreward/LeftTurn-v0", entry_point="rl_demo.envs.leftturn:LeftTurnEnv")
