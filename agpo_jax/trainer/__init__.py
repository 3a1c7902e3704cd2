"""The PPO trainer: one pure, jittable training program (see `ppo.make_train`)."""

from agpo_jax.trainer.ppo import (EvalSnapshot, Trainer, TrainState, episode_length, make_train,
                                  pieces)
from agpo_jax.trainer.rollout import Transition

__all__ = ["EvalSnapshot", "Trainer", "TrainState", "Transition", "episode_length",
           "make_train", "pieces"]
