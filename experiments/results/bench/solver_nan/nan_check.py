"""Do halfcheetah's physics go NaN under random actions with a given MJX solver setting?

    python nan_check.py [SOLVER_ITERATIONS LS_ITERATIONS]   (no arguments: the model's own, 4 and 50)

Env variables: N envs (default 256), T steps (default 1000), BANG=1 for actions of +-1
instead of uniform in [-1, 1]. Prints, for each env, the first step whose observation holds
a NaN (-1: none).
"""
import os
import sys
import time

import jax
import jax.numpy as jnp

from agpo_jax import envs

settings = {}
if len(sys.argv) > 2:
    settings = dict(solver_iterations=int(sys.argv[1]), ls_iterations=int(sys.argv[2]))
env = envs.make("halfcheetah", **settings)
opt = env.brax_env.sys.opt
print("opt.iterations", opt.iterations, "opt.ls_iterations", opt.ls_iterations)
n, length = int(os.environ.get("N", 256)), int(os.environ.get("T", 1000))
bang = bool(os.environ.get("BANG"))
state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))


@jax.jit
def run(state, key):
    def step(s, k):
        a = jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1)
        s = jax.vmap(env.step)(s, jnp.sign(a) if bang else a)
        return s, jnp.isnan(s.obs).any(axis=-1)
    return jax.lax.scan(step, state, jax.random.split(key, length))


t = time.time()
_, nan = run(state, jax.random.PRNGKey(1))
nan = jax.device_get(nan)
first = [int(nan[:, i].argmax()) if nan[:, i].any() else -1 for i in range(n)]
print(f"{n} envs x {length} steps in {time.time() - t:.1f} s (compile included)")
print("envs with a NaN:", sum(f >= 0 for f in first), "first NaN steps:", [f for f in first if f >= 0])
