"""Session 19: does computing V one unroll at a time (5d12fa8) change the numbers?

Two chunks (advance calls) of two seeds on the maze (agpo-iforest) and on a CPU-sized
cartpole_swingup_sparse (pofd); prints the sum of |params| and the value losses. Run it on
the tree of 5d12fa8 and on that tree with ppo.py of a3b6646.
"""
import sys, jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, 'experiments')
import fig5
from agpo_jax.methods import build
for task, method, sets in [("maze", "agpo-iforest", dict(num_evals=2, total_steps=40960)),
                           ("cartpole_swingup_sparse", "pofd", dict(num_envs=256, batch_size=256, num_minibatches=8, num_evals=2, total_steps=2*256*30*8*2))]:
    config = fig5.cell_config(task, method, sets.pop("total_steps"), sets)
    trainer = build(config)
    keys, hp, ax = fig5.programs(config, 2)
    state = jax.jit(jax.vmap(trainer.init, in_axes=ax))(keys, hp)
    adv = jax.jit(jax.vmap(trainer.advance, in_axes=ax))
    for _ in range(2):
        state, m, _ = adv(state, hp)
    leaves = jax.tree.leaves(state.params)
    print(task, method, float(sum(jnp.sum(jnp.abs(l)) for l in leaves)), [float(x) for x in m["train/value_loss"]])
