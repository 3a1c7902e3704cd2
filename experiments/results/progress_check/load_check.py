"""Session 20: does a progress folder carried back from the GPU load into this checkout's
cell? No compile: the train state's shapes come from `jax.eval_shape`, and the eval queue's
template from `eval_queue.snapshot_template` (an `EvalQueue` would compile its evaluate).

    python experiments/results/progress_check/load_check.py TASK METHOD DEMO_MIX|- FOLDER
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, "experiments")
import fig5  # noqa: E402
import progress  # noqa: E402
from eval_queue import snapshot_template  # noqa: E402
from agpo_jax.methods import build  # noqa: E402

task, method, demo_mix, folder = sys.argv[1:5]
config = fig5.cell_config(task, method, fig5.paper_steps(task),
                          {"demo_mix": demo_mix} if demo_mix != "-" else {})
trainer = build(config)
keys, hparams, in_axes = fig5.programs(config, 5)
state = jax.eval_shape(jax.vmap(trainer.init, in_axes=in_axes), keys, hparams)
template = snapshot_template(jax.vmap(trainer.advance, in_axes=in_axes), state, hparams,
                             config.eval_batch)
meta = progress.read_meta(folder)
print("evals recorded", len(meta["rows"]), "snapshots pending", meta.get("pending_steps"))
state, _, _ = progress.load(folder, state, {"eval_queue": template})
arrays = [x for x in jax.tree.leaves(progress._carried(state)) if isinstance(x, jax.Array)]
floats = [x for x in arrays if jnp.issubdtype(x.dtype, jnp.floating)]
print("arrays restored", len(arrays), "all finite", all(bool(jnp.isfinite(x).all()) for x in floats))
print("env steps", np.asarray(state.env_steps))
