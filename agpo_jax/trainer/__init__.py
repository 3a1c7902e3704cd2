"""The PPO trainer: one pure, jittable training program (see `ppo.make_train`)."""

from agpo_jax.trainer.ppo import EvalSnapshot, Trainer, TrainState, Transition, make_train

__all__ = ["EvalSnapshot", "Trainer", "TrainState", "Transition", "make_train"]
