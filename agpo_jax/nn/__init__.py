"""Networks and the observation normaliser, shared by the trainer, the bonuses and the demos.

Nothing here imports the rest of agpo_jax.
"""

from agpo_jax.nn import networks, normalizer
from agpo_jax.nn.policy import make_policy_fn

__all__ = ["make_policy_fn", "networks", "normalizer"]
