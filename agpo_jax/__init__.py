"""agpo_jax: AGPO and its contenders as one jitted JAX program.

    result = agpo_jax.train(agpo_jax.TrainConfig(env="maze"))   # see agpo_jax/api.py
    act = agpo_jax.load_policy(result.run_dir)
"""

from agpo_jax.api import TrainResult, load_policy, train
from agpo_jax.config import TrainConfig

__all__ = ["TrainConfig", "TrainResult", "load_policy", "train"]
