"""The benchmark's learning algorithms: small subclasses of stable-baselines3 classes.

- :class:`~rl_demo.algos.td3.CogTD3`: TD3 with the study's auxiliary TTC loss ("vanilla" and,
  with :class:`rl_demo.cog.CognitiveRewardVecEnv`, "ours");
- :class:`~rl_demo.algos.lagrangian.TD3Lagrangian`: collision as a cost with its own critic and
  a learned multiplier in the actor's loss.
"""

from .lagrangian import TD3Lagrangian
from .td3 import CogTD3, InfoReplayBuffer, InfoReplayBufferSamples

__all__ = ["CogTD3", "InfoReplayBuffer", "InfoReplayBufferSamples", "TD3Lagrangian"]
