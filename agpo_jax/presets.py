"""Per-task settings, applied under explicit overrides. Each says where it comes from.

`preset(env)` returns the TrainConfig field values for a task; the CLI starts
from `TrainConfig()`, applies the task's preset, then the user's flags.
"""

from __future__ import annotations

from typing import Any, Dict

# Brax's PPO settings for halfcheetah (the training notebook's; the reference run in
# ../shared/DEVICE.md used exactly these): 2048 envs, batch 512, unroll 20,
# 32 minibatches, 8 epochs, discount 0.95, lr 3e-4, entropy 1e-3, obs normalisation,
# Brax's default networks (policy 4 x 32, value 5 x 256), and Brax's optimiser: optax.adam
# (eps 1e-8) with no gradient clipping (brax.training.agents.ppo.train's max_grad_norm=None).
# The loss is Brax's too (brax/training/agents/ppo/losses.py, compute_ppo_loss; checked term
# for term in tests/test_brax_parity.py): its advantage estimator, recomputed per minibatch
# with the current value net, the entropy of a fresh reparameterised sample, and the policy's
# last layer at lecun-uniform scale. With them our PPO reached 5,344 (mean of 3 seeds) at
# 19.7M steps, against Brax's reference 5,230 at 17.0M; without them 2,811
# (experiments/results/ppo_vs_brax.md, attempts 2 and 3).
_BRAX_LOSS = dict(policy_init_scale=1.0, advantage_estimator="brax", gae_per_minibatch=True,
                  entropy_estimator="resample")
_BRAX_HALFCHEETAH = dict(
    **_BRAX_LOSS,
    num_envs=2048, batch_size=512, unroll_length=20, num_minibatches=32, update_epochs=8,
    discounting=0.95, learning_rate=3e-4, entropy_cost=1e-3, reward_scaling=1.0,
    normalize_observations=True, policy_hidden=(32, 32, 32, 32), value_hidden=(256,) * 5,
    episode_length=1000, num_evals=20, num_eval_envs=128, total_steps=20_000_000,
    clip_epsilon=0.3, max_grad_norm=0.0, adam_eps=1e-8, gae_lambda=0.95, value_cost=0.5,
    n_trees=100, sample_size=256, buffer_size=65_536, buffer_insert=8_192, refit_every=5,
    bonus_scale=0.1,
)

PRESETS: Dict[str, Dict[str, Any]] = {
    # The maze runs on a CPU in minutes. Our own settings: a small batch, a higher entropy
    # cost to keep exploring a sparse task, and beta small enough that farming the bonus
    # (beta * B per step, B <= 1) is worth less than the goal reward.
    "maze": dict(num_envs=64, batch_size=64, unroll_length=20, num_minibatches=8,
                 update_epochs=4, total_steps=2_500_000, num_evals=10, num_eval_envs=32,
                 entropy_cost=0.05, bonus_scale=0.05, n_trees=25, discounting=0.99),
    "maze_open": dict(num_envs=64, batch_size=64, unroll_length=20, num_minibatches=8,
                      update_epochs=4, total_steps=600_000, num_evals=6, num_eval_envs=32,
                      entropy_cost=0.01),
    "halfcheetah": dict(_BRAX_HALFCHEETAH),
    "halfcheetah_sparse": dict(_BRAX_HALFCHEETAH),
    # Hopper, Walker2d, Swimmer: the halfcheetah settings with Brax's ant/humanoid discount 0.97
    # (the notebook trains these with SAC, so there is no Brax PPO preset to cite). Hopper's
    # and Walker2d's are their sweeps' sources; the choices are below.
    "hopper": dict(_BRAX_HALFCHEETAH, discounting=0.97),
    "walker2d": dict(_BRAX_HALFCHEETAH, discounting=0.97),
    "walker2d_sparse": dict(_BRAX_HALFCHEETAH, discounting=0.97),
    "swimmer": dict(_BRAX_HALFCHEETAH, discounting=0.995),
    # Brax's notebook preset for reacher (reward_scaling 5, unroll 50, 8 epochs, batch 256),
    # without its action_repeat 4, which agpo_jax does not implement; 10M steps as in the paper.
    # Episodes of 50 steps, as Gym's Reacher-v2 that the paper uses (its Table 2: 20
    # trajectories hold 1,000 pairs); Brax's reacher has the same 0.02 s control step.
    # 24 evals, so that each holds one of the budget's 24 updates of 409,600 steps (20 would
    # run 20 updates, 8.2M steps; experiments/results/presets/sweep_reacher_20_evals/).
    "reacher": dict(_BRAX_HALFCHEETAH, reward_scaling=5.0, unroll_length=50, batch_size=256,
                    total_steps=10_000_000, episode_length=50, num_evals=24),
}
# MuJoCo Playground's tuned Brax PPO config for DM Control
# (mujoco_playground/config/dm_control_suite_params.py, brax_ppo_config): unroll 30,
# 32 minibatches, 16 epochs, discount 0.995 (0.95 for FingerSpin), lr 1e-3, entropy 1e-2,
# reward scaling 10, 2048 envs, batch 1024; Brax's optimiser as above (it sets no max_grad_norm)
# at a constant step size.
# These keep our own advantages and init (TrainConfig's defaults), not _BRAX_LOSS: on the
# CPU cartpole check (this preset scaled to 256 envs, 2 seeds, 5.9M steps) ours reached 430
# and Brax's loss 255 (ppo_vs_brax.md). That check, the candidates below and the shipped
# cartpole pool took the entropy at the stored action (entropy_estimator="rollout"), the
# default then; experiments/results/entropy.md measures what the resampled one changes.
_PLAYGROUND_DMC = dict(
    num_envs=2048, batch_size=1024, unroll_length=30, num_minibatches=32, update_epochs=16,
    discounting=0.995, learning_rate=1e-3, entropy_cost=1e-2, reward_scaling=10.0,
    normalize_observations=True, policy_hidden=(32, 32, 32, 32), value_hidden=(256,) * 5,
    num_evals=10, num_eval_envs=128, total_steps=20_000_000, clip_epsilon=0.3,
    max_grad_norm=0.0, adam_eps=1e-8, anneal_learning_rate=False,
    n_trees=100, sample_size=256, buffer_size=65_536, buffer_insert=8_192, refit_every=5,
    bonus_scale=0.1,
)
# The settings each task's preset starts from, before the preset sweep's choice: the
# sweep's candidates (experiments/preset_sweep.py) are changes to these, so that what a
# candidate runs does not depend on which candidate is shipped.
SOURCES: Dict[str, Dict[str, Any]] = {task: dict(p) for task, p in PRESETS.items()}
SOURCES.update(cartpole_swingup=dict(_PLAYGROUND_DMC), cartpole_swingup_sparse=dict(_PLAYGROUND_DMC),
               finger_spin=dict(_PLAYGROUND_DMC, discounting=0.95))
# Cartpole with 4x more updates in the budget (batch 512, 16 minibatches: 245,760 env steps
# per update instead of 983,040, 80 updates in 20M steps), chosen by the rule in
# experiments/preset_sweep.py from four candidates at the resampled entropy: PPO, 5 seeds,
# 20M steps, final eval 813 +- 26 against 662 +- 42 for Playground's settings
# (experiments/results/presets.md). The sparse task takes its dense task's choice.
PRESETS["cartpole_swingup"] = dict(SOURCES["cartpole_swingup"], batch_size=512, num_minibatches=16)
PRESETS["cartpole_swingup_sparse"] = dict(PRESETS["cartpole_swingup"])
# Finger spin with 16x more updates in the budget (batch 256, 8 minibatches: 61,440 env steps
# per update instead of 983,040, 321 updates in 20M steps), PureJaxRL's 256 x 256 networks for
# the policy and the value, and PureJaxRL's linear anneal of the step size over the run
# (anneal_lr), chosen by the same rule from eight candidates in three rounds: 884 +- 90 against
# 650 +- 93 for the 16x updates alone, 622 +- 255 with the wide networks but a fixed step size
# (whose seeds passed 800 and fell back between evals) and 462 +- 32 for Playground's settings
# (experiments/results/presets.md).
PRESETS["finger_spin"] = dict(SOURCES["finger_spin"], batch_size=256, num_minibatches=8,
                              policy_hidden=(256, 256), value_hidden=(256, 256),
                              anneal_learning_rate=True)
# PureJaxRL's PPO for MuJoCo (purejaxrl/ppo_continuous_action.py, whose config trains
# hopper): 2048 envs x 10 steps per update (20,480 env steps: 961 updates in the 20M budget),
# 4 epochs of 32 minibatches, lr 3e-4, discount 0.99, GAE lambda 0.95, clip 0.2, no entropy
# bonus, gradient-norm clip 0.5, Adam eps 1e-5, 256 x 256 networks with a small last policy
# layer; with our loss (GAE once per batch with the rollout's values).
PUREJAXRL = dict(unroll_length=10, batch_size=64, num_minibatches=32, update_epochs=4,
                 learning_rate=3e-4, discounting=0.99, clip_epsilon=0.2, entropy_cost=0.0,
                 max_grad_norm=0.5, policy_hidden=(256, 256), value_hidden=(256, 256),
                 policy_init_scale=0.01, advantage_estimator="gae", gae_per_minibatch=False,
                 adam_eps=1e-5)
# Hopper at PureJaxRL's settings, chosen by the same rule from three candidates: 2,774 +- 783
# against 571 +- 64 for the halfcheetah-derived source settings and 499 +- 128 for those
# with 8x more updates (experiments/results/presets.md).
PRESETS["hopper"] = dict(SOURCES["hopper"], **PUREJAXRL)
# Walker2d the same, by the same rule from the same three candidates: 5,271 +- 420 against
# 869 +- 475 (source settings) and 863 +- 554 (8x more updates). The sparse task takes its
# dense task's choice.
PRESETS["walker2d"] = dict(SOURCES["walker2d"], **PUREJAXRL)
PRESETS["walker2d_sparse"] = dict(PRESETS["walker2d"])
# Swimmer at PureJaxRL's settings with the RL Baselines3 Zoo's swimmer discount 0.9999, chosen
# by the same rule from five candidates in two rounds: 191 +- 119 against 86 +- 17 for
# PureJaxRL's at 0.99 (1.96 s.e.) and 44 +- 9 for the source settings; Brax's settings with
# 8x more updates, and with discount 0.9999, stopped on a non-finite value gradient. The
# seeds split (45 to 337), wider than the difference the choice rests on.
PRESETS["swimmer"] = dict(SOURCES["swimmer"], **dict(PUREJAXRL, discounting=0.9999))
# Reacher with 4x more updates (batch 64, 32 minibatches: 102,400 env steps per update, 97
# updates in 10M steps), chosen by the same rule from three candidates: -3.94 +- 0.16 against
# -4.08 +- 0.06 for Brax's notebook settings (1.77 s.e.) and -5.28 +- 0.21 for PureJaxRL's.
# What holds it near -4 is the approach under the control cost
# (experiments/analysis/reacher_terms.py; experiments/results/presets/sweep_reacher_20_evals/).
PRESETS["reacher"] = dict(SOURCES["reacher"], batch_size=64, num_minibatches=32)


def preset(env: str) -> Dict[str, Any]:
    return dict(PRESETS.get(env, {}))


def source_preset(env: str) -> Dict[str, Any]:
    """The settings `env`'s preset starts from, before the preset sweep's choice."""
    return dict(SOURCES.get(env, {}))
