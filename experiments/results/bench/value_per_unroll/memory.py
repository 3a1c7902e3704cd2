"""Session 19: XLA's memory analysis of a 5-seed cell's chunk program, before fig5.py had
--memory (so that it runs on a3b6646's tree too). TASK=halfcheetah python memory.py agpo-iforest"""
import os
import sys
import time

import jax

sys.path.insert(0, "experiments")
import fig5  # noqa: E402
from agpo_jax.methods import build  # noqa: E402

method = sys.argv[1]
config = fig5.cell_config(os.environ.get("TASK", "cartpole_swingup_sparse"), method, 20_000_000, {})
trainer = build(config)
keys = jax.random.split(jax.random.PRNGKey(0), 5)
hp = config.hparams()
t = time.time()
state = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), keys, hp)
c = jax.jit(jax.vmap(trainer.advance, in_axes=(0, None))).lower(state, hp).compile()
m = c.memory_analysis()
print(method, "compile", round(time.time() - t), "s", "temp GB", m.temp_size_in_bytes / 1e9,
      "arg GB", m.argument_size_in_bytes / 1e9, "out GB", m.output_size_in_bytes / 1e9)
