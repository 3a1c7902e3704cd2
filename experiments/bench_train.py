"""One benchmark for the whole trainer, also the PPO-vs-Brax timing.

Rows, each in its own subprocess so that its peak GPU memory is its own:
  raw        vmapped env.step with random actions at the trainer's env count (the ceiling)
  brax_ppo   brax.training.agents.ppo.train, through the device_put_replicated shim
  ppo        our PPO
  agpo_if    our AGPO with the isolation forest
  agpo_svm   our AGPO with the one-class SVM
  agpo_if_5  AGPO (iforest), 5 seeds in one vmapped program
  ppo_5      our PPO, 5 seeds in one vmapped program: a Fig. 5 or preset cell's program, so
             5 x the budget / its steps/s is such a cell's training time alone (not in the
             default set)
  pieces_ppo, pieces_agpo_if, pieces_agpo_svm (not in the default set)
             each compiled piece of one update timed apart (rollout, bonus update,
             learn = GAE + epochs x minibatches, evaluate), to show where the time goes
  eval_batch (not in the default set) one eval alone, then the preset's config.eval_batch
             evals in one vmapped program (what trainer.train, fig5.py, make_demos.py
             and the CLI's --eval-batch run), each timed once after its compile

Every row uses the env's preset (Brax's halfcheetah PPO settings by default) and
reports env steps/s after compile, compile time and peak device memory, as JSON
lines and as a markdown table.

    python experiments/bench_train.py --steps 2000000 --out experiments/results/bench_train.md
    python experiments/bench_train.py --tiny           # CPU smoke: maze, a few updates, no Brax
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time

from provenance import command, commit, device_kind, run_header

ROWS = ("raw", "brax_ppo", "ppo", "agpo_if", "agpo_svm", "agpo_if_5")


def _peak_memory_mb():
    import jax
    stats = jax.devices()[0].memory_stats() or {}
    return round(stats.get("peak_bytes_in_use", 0) / 2**20, 1)


SETTINGS = {}  # --set FIELD=VALUE, applied to every row's config; brax_ppo takes the fields
#               it passes to Brax (batch shape, coefficients, seed), not ours alone (method, bonus)


def _config(env, steps, tiny, **changes):
    from agpo_jax.config import TrainConfig
    from agpo_jax.presets import preset

    values = dict(preset(env), env=env, total_steps=steps, num_evals=1, **changes)
    if tiny:
        values.update(num_envs=16, batch_size=16, num_minibatches=2, unroll_length=5,
                      update_epochs=1, num_eval_envs=2, n_trees=5, buffer_size=256,
                      buffer_insert=32, ocsvm_samples=32, episode_length=20)
    values.update(SETTINGS)
    return TrainConfig(**values)


def row_raw(env_name, steps, tiny):
    import jax
    from agpo_jax import envs

    config = _config(env_name, steps, tiny)
    env = envs.wrap(envs.make(env_name), config.episode_length or None)
    n, length = config.ppo.num_envs, 100
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))

    @jax.jit
    def run(state, key):
        def step(s, k):
            action = jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1)
            return env.step(s, action), ()
        return jax.lax.scan(step, state, jax.random.split(key, length))[0]

    t = time.time()
    state = jax.block_until_ready(run(state, jax.random.PRNGKey(1)))
    compile_time = time.time() - t
    # A scan's output state can differ from reset's in weak types, so the first call on it
    # traces again; _best_time's warm-up call takes that, then it times three.
    best = _best_time(lambda: run(state, jax.random.PRNGKey(2)))
    return {"steps_per_s": n * length / best, "compile_s": compile_time, "envs": n, "seeds": 1}


STAND_IN_PAIRS = 20_000  # the size of the paper's default demo set (Table 2)


def _build(config, pieces=False):
    """The trainer (with `pieces`, methods.build_pieces). Where the task ships no demo pool
    yet, its demo-using methods get a stand-in set (`STAND_IN_PAIRS` Gaussian states,
    uniform actions): the detectors' and the bonus's cost depends on the number of pairs,
    not on what they show."""
    import numpy as np
    from agpo_jax import demos as demo_lib
    from agpo_jax import envs
    from agpo_jax.methods import build, build_pieces

    make = build_pieces if pieces else build
    env = envs.make(config.env)
    if not config.uses_demos or config.demo.demos or os.path.exists(demo_lib.pool_path(config.env)):
        return make(config, env), ""
    rng = np.random.default_rng(0)
    n, length = STAND_IN_PAIRS, 1000
    obs = rng.normal(size=(n, env.observation_size)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, env.action_size)).astype(np.float32)
    stand_in = demo_lib.from_trajectories(
        np.split(obs, n // length), np.split(actions, n // length),
        [k % 4 for k in range(n // length)], [0.0] * (n // length), dict(env=config.env))
    return make(config, env, stand_in), f"stand-in demos ({n:,} random pairs: no pool ships)"


def row_ours(env_name, steps, tiny, method, detector="iforest", seeds=1):
    import jax

    config = _config(env_name, steps, tiny, method=method, detector=detector)
    trainer, demo_note = _build(config)
    _stage(f"{method}/{detector} x {seeds} seed(s): trainer built")
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    hparams = config.hparams()
    init = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))
    chunk = jax.jit(jax.vmap(trainer.step, in_axes=(0, None)))
    t = time.time()
    state = jax.block_until_ready(init(keys, hparams))
    compiled = chunk.lower(state, hparams).compile()
    compile_time = time.time() - t
    t = time.time()
    state, metrics, snapshots = compiled(state, hparams)
    jax.block_until_ready(metrics)
    elapsed = time.time() - t
    # The chunk ends with one eval; Brax's training/sps leaves its evals out, so time the
    # eval alone too and report the training rate without it.
    _stage(f"chunk done in {elapsed:.1f} s after a {compile_time:.1f} s compile")
    eval_s = _time_once(jax.jit(jax.vmap(jax.vmap(trainer.evaluate))), snapshots)
    _stage(f"eval alone {eval_s:.1f} s")
    steps = seeds * config.steps_per_eval
    return {"steps_per_s": steps / elapsed, "compile_s": compile_time,
            "train_steps_per_s": steps / max(elapsed - eval_s, 1e-9), "eval_s": eval_s,
            "envs": config.ppo.num_envs, "seeds": seeds, "wall_s": elapsed,
            "env_steps_per_seed": config.steps_per_eval,
            "eval_return": float(metrics["eval/task_return"].mean()), "demos": demo_note}


def _stage(message):
    """A timestamped line on stderr, so that a row cut off by --row-timeout shows where."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _time_once(jitted, *args):
    """Seconds of one call of `jitted`, compiled apart first: for the eval, a thousand
    sequential env steps, too long to run more than once per row."""
    import jax
    compiled = jitted.lower(*args).compile()
    t = time.time()
    jax.block_until_ready(compiled(*args))
    return time.time() - t


def _best_time(fn, repeats=3):
    import jax
    jax.block_until_ready(fn())  # compile
    best = float("inf")
    for _ in range(repeats):
        t = time.time()
        jax.block_until_ready(fn())
        best = min(best, time.time() - t)
    return best


def row_pieces(env_name, steps, tiny, method, detector="iforest"):
    """Seconds per update of each piece of the trainer, compiled and timed apart.

    The bonus update's cost is averaged over `refit_every` updates (one refit per
    refit_every calls, a buffer insert on the others)."""
    import jax
    import jax.numpy as jnp

    config = _config(env_name, steps, tiny, method=method, detector=detector)
    trainer, _ = _build(config)
    parts, demo_note = _build(config, pieces=True)
    hparams = config.hparams()
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(0), hparams))
    pieces = {name: jax.jit(parts[name]) for name in ("rollout", "bonus_update", "learn",
                                                       "evaluate")}
    data = jax.block_until_ready(pieces["rollout"](state))
    seconds = {"rollout": _best_time(lambda: pieces["rollout"](state)),
               "learn": _best_time(lambda: pieces["learn"](state, data, hparams))}
    every = config.agpo.refit_every
    refit = state.replace(update_step=jnp.asarray(every - 1, jnp.int32))
    insert = state.replace(update_step=jnp.asarray(0, jnp.int32))
    seconds["bonus_update"] = ((every - 1) * _best_time(lambda: pieces["bonus_update"](insert, data, hparams))
                               + _best_time(lambda: pieces["bonus_update"](refit, data, hparams))) / every
    seconds["evaluate"] = _time_once(pieces["evaluate"], state) / config.updates_per_eval  # one eval per chunk
    total = sum(seconds.values())
    return {"steps_per_s": config.steps_per_update / total, "compile_s": None,
            "envs": config.ppo.num_envs, "seeds": 1,
            "pieces_ms": {k: round(1e3 * v, 3) for k, v in seconds.items()},
            "pieces_share": {k: round(v / total, 3) for k, v in seconds.items()},
            "demos": demo_note}


def row_eval_batch(env_name, steps, tiny):
    """Seconds of one eval, and of the preset's eval_batch evals in one program."""
    import jax
    import jax.numpy as jnp
    from agpo_jax.config import TrainConfig
    from agpo_jax.presets import preset
    from agpo_jax import envs
    from agpo_jax.trainer import EvalSnapshot, episode_length

    config = _config(env_name, steps, tiny, method="ppo")
    batch = TrainConfig(**{**preset(env_name), "env": env_name, "num_envs": config.ppo.num_envs,
                           "num_eval_envs": config.num_eval_envs}).eval_batch
    trainer, _ = _build(config)
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(0), config.hparams()))
    one = EvalSnapshot(state.params["policy"], state.obs_stats, state.key)
    many = jax.tree.map(lambda x: jnp.stack([x] * batch), one)
    many = many._replace(key=jax.random.split(state.key, batch))
    _stage(f"eval_batch: trainer built; batch {batch}")
    one_s = _time_once(jax.jit(trainer.evaluate), one)
    _stage(f"one eval {one_s:.1f} s")
    batch_s = _time_once(jax.jit(jax.vmap(trainer.evaluate)), many)
    _stage(f"{batch} evals batched {batch_s:.1f} s")
    steps_per_eval = config.num_eval_envs * episode_length(config, envs.make(env_name))
    return {"steps_per_s": batch * steps_per_eval / batch_s, "compile_s": None,
            "envs": batch * config.num_eval_envs, "seeds": 1, "eval_batch": batch,
            "eval_s_one": one_s, "eval_s_batch": batch_s,
            "one_eval_steps_per_s": steps_per_eval / one_s}


def row_brax(env_name, steps, tiny):
    from brax_reference import brax_ppo_train

    config = _config(env_name, steps, tiny)
    times = []

    def progress(step, metrics):
        times.append((step, time.time(), dict(metrics)))
        _stage(f"brax_ppo: progress at step {step}")

    t0 = time.time()
    _stage("brax_ppo: starting")
    # num_evals=3: two training epochs; the second one is free of compilation.
    brax_ppo_train(config, 3, progress)
    last = times[-1][2]
    sps = float(last.get("training/sps", 0.0))
    first_epoch = times[1][1] - times[0][1]
    second_epoch = times[2][1] - times[1][1]
    return {"steps_per_s": sps, "train_steps_per_s": sps,
            "compile_s": max(first_epoch - second_epoch, 0.0) + (times[0][1] - t0),
            "envs": config.ppo.num_envs, "seeds": 1, "eval_return": float(last.get("eval/episode_reward", 0))}


# row name -> (function, its keyword arguments after (env_name, steps, tiny))
_ROW_FUNCTIONS = {
    "raw": (row_raw, {}), "brax_ppo": (row_brax, {}),
    "ppo": (row_ours, dict(method="ppo")),
    "agpo_if": (row_ours, dict(method="agpo", detector="iforest")),
    "agpo_svm": (row_ours, dict(method="agpo", detector="ocsvm")),
    "agpo_if_5": (row_ours, dict(method="agpo", detector="iforest", seeds=5)),
    "ppo_5": (row_ours, dict(method="ppo", seeds=5)),
    "pieces_ppo": (row_pieces, dict(method="ppo")),
    "pieces_agpo_if": (row_pieces, dict(method="agpo", detector="iforest")),
    "pieces_agpo_svm": (row_pieces, dict(method="agpo", detector="ocsvm")),
    "eval_batch": (row_eval_batch, {}),
}


def run_row(name, env_name, steps, tiny):
    function, options = _ROW_FUNCTIONS[name]  # names are checked in main()
    result = function(env_name, steps, tiny, **options)
    result["peak_mem_mb"] = _peak_memory_mb()
    return result


def markdown(results, args, device):
    revision = commit()
    changes = f"; settings changed: {', '.join(args.set)}" if args.set else ""
    lines = [f"# bench_train: {args.env}, {args.steps:,} env steps per seed{changes}", "",
             f"- device: {device}", f"- date: {datetime.date.today().isoformat()}",
             f"- commit: {revision}", f"- command: `{command('experiments/bench_train.py')}`",
             "", "env steps/s counts the chunk's one eval; training steps/s leaves it out, as Brax's "
             "training/sps does.", "",
             "| row | envs x seeds | env steps/s | training steps/s | compile s | peak mem MB | notes |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for name, r in results.items():
        if "error" in r:
            lines.append(f"| {name} | | | | | | failed: {r['error'][:120]} |")
            continue
        note = f"eval return {r['eval_return']:.1f}" if "eval_return" in r else ""
        if "pieces_ms" in r:
            note = "ms per update: " + ", ".join(
                f"{k} {v:g} ({100 * r['pieces_share'][k]:.0f}%)" for k, v in r["pieces_ms"].items())
        if "eval_batch" in r:
            note = (f"eval env steps/s; one eval of {r['envs'] // r['eval_batch']} envs "
                    f"{r['eval_s_one']:.1f} s, {r['eval_batch']} batched {r['eval_s_batch']:.1f} s "
                    f"({r['eval_s_batch'] / max(r['eval_s_one'], 1e-9):.2f}x one)")
        note = "; ".join(x for x in (note, r.get("demos", "")) if x)
        train_sps = r.get("train_steps_per_s")
        lines.append(f"| {name} | {r['envs']} x {r['seeds']} | {r['steps_per_s']:,.0f} | "
                     f"{'-' if train_sps is None else format(train_sps, ',.0f')} | "
                     f"{'-' if r['compile_s'] is None else format(r['compile_s'], '.1f')} | "
                     f"{r['peak_mem_mb']:,.0f} | {note} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--steps", type=int, default=2_000_000)
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--tiny", action="store_true", help="CPU smoke configuration (maze)")
    parser.add_argument("--out", default=None, help="markdown table path")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a config change for every row, e.g. num_envs=8192 (brax_ppo: the "
                             "fields it passes to Brax, such as seed)")
    parser.add_argument("--log-dir", default=None, help="keep each row's stderr here")
    parser.add_argument("--row-timeout", type=float, default=None, help="seconds per row")
    parser.add_argument("--row", default=None, help=argparse.SUPPRESS)  # child process
    args = parser.parse_args()
    if args.tiny and args.env == "halfcheetah":
        args.env, args.steps = "maze", 640
    from agpo_jax.config import parse_assignments
    try:
        SETTINGS.update(parse_assignments(args.set))
    except ValueError as error:
        parser.error(f"--set: {error}")
    unknown = [r for r in (args.row or args.rows).split(",") if r not in _ROW_FUNCTIONS]
    if unknown:
        parser.error(f"unknown row(s) {', '.join(unknown)}; rows are {', '.join(_ROW_FUNCTIONS)}")
    if args.row:
        print("RESULT " + json.dumps(run_row(args.row, args.env, args.steps, args.tiny)))
        return
    device = device_kind()
    results = {}
    for name in args.rows.split(","):
        cmd = [sys.executable, __file__, "--row", name, "--env", args.env, "--steps", str(args.steps)]
        cmd += ["--tiny"] if args.tiny else []
        cmd += [f"--set={item}" for item in args.set]
        stdout, stderr, failed = run_child(cmd, args.row_timeout)
        if args.log_dir:
            os.makedirs(args.log_dir, exist_ok=True)
            with open(os.path.join(args.log_dir, f"{name}.log"), "w") as f:
                f.write(stdout + "\n--- stderr ---\n" + stderr)
        found = [l for l in stdout.splitlines() if l.startswith("RESULT ")]
        if failed or not found:
            results[name] = {"error": (stderr.strip().splitlines() or ["no output"])[-1]}
        else:
            results[name] = json.loads(found[-1][7:])
        print(name, json.dumps(results[name]), flush=True)
        _write(results, args, device)  # after every row, so that a cut-off run keeps what it measured
    return results


def run_child(cmd, timeout):
    """(stdout, stderr, failed) of a row's process. One cut off at `timeout` seconds keeps
    what it printed, its stage lines included, so that its log shows where the time went."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        return proc.stdout, proc.stderr, proc.returncode != 0
    except subprocess.TimeoutExpired as cut:
        stdout, stderr = (x.decode() if isinstance(x, bytes) else (x or "")
                          for x in (cut.stdout, cut.stderr))
        return stdout, stderr + f"\ntimed out after {timeout} s", True


def _write(results, args, device):
    table = markdown(results, args, device)
    print(table)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            f.write(table)
        with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
            json.dump({"device": device, **run_header("experiments/bench_train.py", None),
                       "env": args.env, "steps": args.steps, "settings": args.set,
                       "results": results, "argv": sys.argv[1:]}, f, indent=2)


if __name__ == "__main__":
    main()
