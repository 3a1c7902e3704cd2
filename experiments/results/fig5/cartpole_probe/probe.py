"""Session 15's ad-hoc probe of why AGPO scores exactly 0 on cartpole_swingup_sparse.

Part 1, the A_d landscape: A_d fitted as the trainer fits it (the preset's iforest, the
default demo set, calibrated), then 1 - A_d on groups of demo pairs and on chosen pairs.
Part 2, where the learner goes: ppo and agpo-iforest trained at a CPU scale (256 envs,
batch 256, 8 minibatches, 4 epochs, seed 0) for N updates, then one more rollout of the
trained policy, whose states are summarised.

    python experiments/results/fig5/cartpole_probe/probe.py [updates]
    python experiments/results/fig5/cartpole_probe/probe.py updates demo5   # part 2 only,
        agpo-iforest on another demo set (a --demo-mix value)
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax import methods
from agpo_jax.bonuses.agpo import fit_standardized, make_detector, score_standardized
from agpo_jax.config import TrainConfig
from agpo_jax.demos import resolve_demos
from agpo_jax.presets import preset

TASK = "cartpole_swingup_sparse"


def in_reward_region(obs):
    """Where the sparse task rewards (Playground's: cart within 0.25, pole cos >= 0.995)."""
    return (np.abs(obs[:, 0]) <= 0.25) & (obs[:, 1] >= 0.995)


def config(method, demo_mix="", detector="iforest"):
    """The preset at the CPU scale of this probe (and of diag.py beside it)."""
    values = dict(preset(TASK))
    values.update(method=method, detector=detector, num_envs=256, batch_size=256,
                  num_minibatches=8, update_epochs=4, total_steps=2_000_000, num_evals=20,
                  demo_mix=demo_mix)
    return TrainConfig(env=TASK, **values)


def landscape():
    cfg = config("agpo")
    demos = resolve_demos(cfg, 5, 1)
    detector = make_detector(cfg)
    fitted = fit_standardized(detector, jax.random.PRNGKey(0), jnp.asarray(demos.pairs()))
    density = lambda x: 1.0 - np.asarray(score_standardized(detector, fitted, jnp.asarray(x, jnp.float32)))
    d, o = density(demos.pairs()), demos.obs
    goal = in_reward_region(o)
    print("Part 1: 1 - A_d, A_d fitted on the default demo set", demos.pairs().shape)
    for k in range(4):
        print(f"  demo pairs of Source {k + 1}: {d[demos.source == k].mean():.3f}")
    print(f"  demo pairs in the reward region ({goal.sum()}): {d[goal].mean():.3f}; "
          f"the rest: {d[~goal].mean():.3f}")
    hanging = o[:, 1] < -0.9
    print(f"  demo pairs hanging (cos < -0.9, {hanging.sum()}): {d[hanging].mean():.3f}")
    for name, state in (("hanging at rest", [0, -1, 0, 0, 0]), ("balanced upright", [0, 1, 0, 0, 0])):
        for a in (-1.0, -0.5, 0.0, 0.5, 1.0):
            print(f"  {name}, action {a:+.1f}: {density([state + [a]])[0]:.3f}")


def updates_of(cfg, updates):
    """Trains cfg from seed 0, yielding (trainer, state, metrics) after each update."""
    trainer = methods.build(cfg)
    hparams = cfg.hparams()
    state = trainer.init(jax.random.PRNGKey(0), hparams)
    advance = jax.jit(trainer.advance)
    for _ in range(updates):
        state, metrics, _ = advance(state, hparams)
        yield trainer, state, metrics


def trained(method, updates, demo_mix=""):
    cfg = config(method, demo_mix)
    for trainer, state, _ in updates_of(cfg, updates):
        pass
    data = jax.jit(trainer.pieces["rollout"])(state)
    obs, act = np.asarray(data.obs).reshape(-1, 5), np.asarray(data.action).reshape(-1)
    print(f"  {method}: a rollout of {obs.shape[0]:,} steps", flush=True)
    goal = in_reward_region(obs)
    print(f"  {method}{' on ' + demo_mix if demo_mix else ''}, {updates} x {cfg.steps_per_eval:,} steps: pole cos mean {obs[:, 1].mean():+.3f}, "
          f"cos > 0 in {np.mean(obs[:, 1] > 0):.3f} of states, in the reward region {goal.mean():.4f}, "
          f"|pole angular velocity| mean {np.abs(obs[:, 4]).mean():.2f}, |action| mean {np.abs(act).mean():.3f}, "
          f"bonus mean {float(np.mean(data.bonus)):.3f}", flush=True)


if __name__ == "__main__":
    updates = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    if len(sys.argv) > 2:
        trained("agpo", updates, sys.argv[2])
        sys.exit()
    landscape()
    print("Part 2: the learner's states in one rollout of its policy after training")
    for method in ("ppo", "agpo"):
        trained(method, updates)
