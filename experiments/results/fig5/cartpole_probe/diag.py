"""Session 15: finiteness and bonus statistics of AGPO on cartpole_swingup_sparse, CPU.

At probe.py's CPU scale, N updates of `method` with `detector`, printing after each
whether the parameters are finite and the update's bonus and training metrics.

    python experiments/results/fig5/cartpole_probe/diag.py agpo iforest 8   # diag_agpo_iforest.txt
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np

from probe import config, updates_of

SHOWN = ("bonus", "train/env", "train/episode_return", "train/policy", "train/entropy",
         "train/grad", "train/value")

if __name__ == "__main__":
    method, detector, updates = sys.argv[1], sys.argv[2], int(sys.argv[3])
    cfg = config(method, detector=detector)
    for i, (_, state, metrics) in enumerate(updates_of(cfg, updates)):
        finite = all(bool(jnp.isfinite(x).all()) for x in jax.tree.leaves(state.params))
        print(i, "finite", finite, {k: round(float(np.mean(v)), 4) for k, v in metrics.items()
                                    if k.startswith(SHOWN)}, flush=True)
