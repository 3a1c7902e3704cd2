# Session 15: finiteness and bonus statistics of AGPO (iforest) on cartpole_swingup_sparse, CPU.
# Run as: .venv/bin/python experiments/results/fig5/cartpole_probe/diag.py agpo iforest 8 (commit 60d187b).
import sys, dataclasses, jax, jax.numpy as jnp, numpy as np
from agpo_jax.presets import preset
from agpo_jax.config import TrainConfig
from agpo_jax import methods
method, det = sys.argv[1], sys.argv[2]
v = dict(preset("cartpole_swingup_sparse"))
v.update(method=method, detector=det, num_envs=256, batch_size=256, num_minibatches=8, update_epochs=4, total_steps=2000000, num_evals=20)
cfg = TrainConfig(env="cartpole_swingup_sparse", **v)
tr = methods.build(cfg)
hp = cfg.hparams()
state = tr.init(jax.random.PRNGKey(0), hp)
adv = jax.jit(tr.advance)
for i in range(int(sys.argv[3])):
    state, m, snap = adv(state, hp)
    fin = all(bool(jnp.isfinite(x).all()) for x in jax.tree.leaves(state.params))
    print(i, "finite", fin, {k: round(float(np.mean(v)), 4) for k, v in m.items() if k.startswith(("bonus", "train/env", "train/episode_return", "train/policy", "train/entropy", "train/grad", "train/value"))}, flush=True)
