"""Sharded runs on 4 forced host devices equal the single-device program.

XLA_FLAGS must be set before jax starts, so each case runs in a fresh interpreter.
"""

import json
import os
import subprocess
import sys

import pytest
from conftest import run_for_result, xla_env

SCRIPT = r"""
import json, sys
import jax, numpy as np
from agpo_jax import envs, parallel, checkpoint
from agpo_jax.config import TrainConfig
from agpo_jax.trainer import make_train

assert len(jax.devices()) == 4, jax.devices()
config = TrainConfig(env="maze", method="ppo", num_envs=16, batch_size=16, num_minibatches=2,
                     unroll_length=5, update_epochs=2, num_evals=2, num_eval_envs=4,
                     total_steps=640, policy_hidden=(16,), value_hidden=(16,))
trainer = make_train(config, envs.make("maze"))
hp = config.hparams()
init = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))
chunk = jax.jit(jax.vmap(lambda s, h: trainer.step(s, h)[:2], in_axes=(0, None)))
keys = jax.random.split(jax.random.PRNGKey(0), 4)

def run(n_devices, layout, state=None, chunks=2):
    mesh = parallel.make_mesh(n_devices)
    state = parallel.place_state(init(keys, hp) if state is None else state, mesh, layout)
    out = []
    for _ in range(chunks):
        state, m = chunk(state, parallel.replicate(hp, mesh))
        out.append(np.asarray(m["train/value_loss"]))
    return state, np.stack(out)

case = sys.argv[1]
result = {}
if case == "runs":
    _, one = run(1, "env")
    state, four = run(4, "env")
    result["env"] = dict(one=one.tolist(), four=four.tolist(),
                         shards=len(state.env_state.obs.sharding.device_set))
    state, seeds = run(4, "seeds")
    result["seeds"] = dict(one=one.tolist(), four=seeds.tolist(),
                           shards=len(state.key.sharding.device_set))
    state, _ = run(4, "env", chunks=1)
    checkpoint.save(sys.argv[2], 1, state, {"rows": []})
    restored, _ = checkpoint.restore(sys.argv[2], init(keys, hp))
    _, resumed = run(1, "env", state=jax.tree.map(jax.numpy.asarray, restored), chunks=1)
    result["checkpoint"] = dict(resumed=resumed.tolist(), straight=one[1:].tolist())
elif case == "errors":
    for name, args in {"env": (4, "env", 10, 1), "seeds": (4, "seeds", 16, 3),
                       "count": (8, "env", 16, 1)}.items():
        try:
            parallel.check_layout(*args)
        except ValueError as error:
            result[name] = str(error)
print("RESULT " + json.dumps(result))
"""


def run_case(case, *extra):
    env = xla_env(XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    return run_for_result([sys.executable, "-c", SCRIPT, case, *extra], env, 900)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return run_case("runs", str(tmp_path_factory.mktemp("ckpt") / "ckpt"))


@pytest.mark.slow
def test_env_sharded_run_equals_one_device(runs):
    import numpy as np
    assert runs["env"]["shards"] == 4
    np.testing.assert_allclose(runs["env"]["four"], runs["env"]["one"], rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_seed_sharded_sweep_equals_unsharded(runs):
    import numpy as np
    assert runs["seeds"]["shards"] == 4
    np.testing.assert_allclose(runs["seeds"]["four"], runs["seeds"]["one"], rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_checkpoint_moves_from_four_devices_to_one(runs):
    import numpy as np
    np.testing.assert_allclose(runs["checkpoint"]["resumed"], runs["checkpoint"]["straight"],
                               rtol=1e-4, atol=1e-6)


def test_layout_errors_name_the_fix():
    result = run_case("errors")
    assert "set --num-envs to a multiple of 4" in result["env"]
    assert "use a multiple of 4 seeds" in result["seeds"]
    assert "this host has 4 device(s)" in result["count"]


@pytest.mark.slow
def test_bench_multigpu_runs_on_forced_host_devices():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = xla_env(XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, os.path.join(root, "experiments", "bench_multigpu.py"),
                           "--tiny", "--devices", "1,2", "--layouts", "seeds", "--method", "ppo"],
                          capture_output=True, text=True, timeout=600, env=env, cwd=root)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert [(r["devices"], r["seeds"]) for r in rows] == [(1, 1), (2, 2)]
    assert rows[0]["efficiency"] == 1.0 and rows[1]["efficiency"] > 0
