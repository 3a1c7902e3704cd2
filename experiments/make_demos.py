"""Makes a task's imperfect demonstrators and its demo pool. Runs on the GPU.

For one dense task it:
  1. trains PPO with the task's preset, `--seeds` seeds vmapped in one program, and keeps
     the policy (parameters and observation normaliser) of every seed at every eval;
  2. picks four sources of distinct quality from those snapshots: Source 1 is the best
     one; Sources 2-4 are the snapshots whose eval returns lie nearest to 45%, 30% and
     15% of the way from the worst snapshot's return to the best's (checkpoints early in
     training and other seeds, as in the paper's Table 1). With `--match-table1` (or
     `--targets R1,R2,R3,R4`) each source is instead the unused snapshot nearest the
     paper's return for it, and the record says which sources miss their band (15% of the
     paper's return, 0.5 on Reacher) and by how much. With `--rescore-episodes N`
     every snapshot is first scored again over N deterministic episodes, for tasks (such
     as reacher, with its random targets) whose training evals are too noisy to rank
     snapshots; if the chosen sources still come out of order in the pool, nothing is
     written and the message says so;
  3. rolls out `POOL_COUNTS` deterministic episodes of each source (at least 10) and
     records each source's mean return and std over them;
  4. writes `<task>_pool.npz` (the demo format of agpo_jax/demos/dataset.py),
     `<task>_sources.npz` (the four policies, agpo_jax/demos/policies.py),
     `<task>_train.csv` (the PPO learning curve per seed) and `<task>_demos.json`
     (timings, the choice of sources and the reload check);
  5. reloads each source from the written file, rolls out fresh episodes and compares
     their mean return with the recorded one (the reload check).

`--also RECORD` (repeatable) adds the final policies of an earlier PPO cell at the same
preset (a `fig5.py` record, whose `_policies.npz` lies beside it) to the snapshots, as
candidates for the sources: a source whose band no snapshot of this run reaches can then
come from another run's seeds (a preset cell's finals) while this run stops early for the
weaker sources. It needs `--rescore-episodes`, so that every candidate is scored the same
way, and the record's PPO settings must be this run's.

`--pool-task T` scores the snapshots on T and makes T's pool and sources from them
(`T_pool.npz`, whose header's returns are T's): a sparse task's own pool from its dense
task's training, which the same `--out` reuses.

Training (agpo_jax/loop.py) checkpoints into the folder `<task>_progress` after every
call of evals. With `--time-budget` and `--train-only`, a call that runs out of time
stops there, and the next call with the same `--out` goes on from it, so a long run can
span several jobs.

    python experiments/make_demos.py --task halfcheetah --out /tmp/demos   # on the device
    python experiments/make_demos.py --task hopper --match-table1 --out /tmp/demos
    python experiments/make_demos.py --task cartpole_swingup --pool-task cartpole_swingup_sparse \
        --rescore-episodes 10 --match-table1 --out /tmp/demos  # picked by the sparse return
    python experiments/make_demos.py --tiny --out /tmp/demos               # CPU smoke (maze)

Copy the pool and sources files into agpo_jax/data/ and the rest into
experiments/results/demos/.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import time

import numpy as np

from provenance import command, commit, device_kind

TASKS = ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "cartpole_swingup",
         "finger_spin")
FRACTIONS = (0.45, 0.30, 0.15)  # where Sources 2-4 sit between the worst and the best snapshot
# The paper's Table 1: each source's average return. `--match-table1` picks the snapshots
# nearest these; a source is in its band within 15% of the paper's return (0.5 on Reacher).
TABLE1 = {"halfcheetah": (5472, 2018, 1513, 1040), "hopper": (2579, 1251, 1115, 859),
          "reacher": (-1.8, -3.4, -5.1, -9.0), "swimmer": (128.3, 116.5, 84.8, 48.7),
          "walker2d": (6185, 3921, 1037, 455), "cartpole_swingup_sparse": (825, 309, 121, 10.6),
          "finger_spin": (954, 838, 590, 293)}


def half_width(task: str, target: float) -> float:
    return 0.5 if task == "reacher" else 0.15 * abs(target)


def _snapshots(eval_returns: np.ndarray, also_returns=()) -> list:
    """(return, eval index, seed) of every snapshot, then (return, "also", i) of each
    --also program."""
    return ([(float(eval_returns[e, s]), e, s) for e in range(eval_returns.shape[0])
             for s in range(eval_returns.shape[1])] +
            [(float(r), "also", i) for i, r in enumerate(also_returns)])


def _nearest(flat: list, targets, chosen=()) -> list:
    """`chosen` ids, then for each target the id of the unused candidate whose return lies
    nearest it (the later in `flat` on a tie: a later eval of this run, and an --also
    program before any snapshot)."""
    chosen = list(chosen)
    for target in targets:
        rest = [(i, c) for i, c in enumerate(flat) if c[1:] not in chosen]
        chosen.append(min(rest, key=lambda ic: (abs(ic[1][0] - target), -ic[0]))[1][1:])
    return chosen


def choose_sources(eval_returns: np.ndarray, fractions=FRACTIONS, also_returns=()):
    """eval_returns [evals, seeds] -> four (eval index, seed) snapshots, Source 1 first
    (("also", i) for the i-th --also program, whose returns are `also_returns`).

    Source 1 is the best snapshot; each other source is the unused snapshot whose return
    lies nearest to worst + fraction * (best - worst)."""
    flat = _snapshots(eval_returns, also_returns)
    best, worst = max(flat, key=lambda c: c[0]), min(c[0] for c in flat)
    return _nearest(flat, [worst + f * (best[0] - worst) for f in fractions], [best[1:]])


def train_snapshots(config, env, seeds, log, time_budget, t_start, progress_path, eval_batch=0,
                    call_info=None):
    """PPO with `seeds` vmapped seeds (agpo_jax.loop); keeps each eval's policies on the host.

    It checkpoints after every call into `progress_path` (without the env states; the
    policies so far included), and a later call resumes from there with fresh episodes.
    Returns (snapshots, rows, compile_s, train_s, status): snapshots[e] the policies
    (params, normaliser) of eval e, leaves [seeds]; rows [env steps, train s, return per seed].
    status["calls"] lists every call of the run ({device, date, commit} of `call_info`, and
    the evals it ran), since a resumed run's record would otherwise name only the last card."""
    import jax

    from agpo_jax import loop
    from agpo_jax.methods import build

    batch = eval_batch or loop.default_batch(config, time_budget)
    loop.check_batch(batch, config.num_evals)  # before any compile
    trainer = build(config, env=env)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), seeds)
    hparams = config.hparams()
    shapes = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), keys, hparams)
    # Every eval's policies in one fixed-shape array, so a checkpoint can hold them.
    kept = jax.tree.map(lambda x: np.zeros((config.num_evals,) + x.shape, x.dtype),
                        (shapes.params["policy"], shapes.obs_stats))
    saver = loop.Checkpointer(progress_path, env_states=False)
    program = loop.start(trainer, keys, hparams, num_evals=config.num_evals, eval_batch=batch,
                         checkpointer=saver, extras=kept)
    kept = jax.tree.map(np.array, program.extras)  # writable host copies
    meta = program.meta.get("demos", dict(rows=[], compile_s=program.compile_s))
    if program.done:
        log(f"resumed from {progress_path} at eval {program.done}; "
            + ("envs reset" if program.call else "nothing left to train"))
    if program.call:
        log(f"compiled in {program.compile_s:.1f} s; {config.num_evals} evals of "
            f"{config.steps_per_eval:,} steps per seed, {seeds} seeds x {config.ppo.num_envs} "
            f"envs; evals {batch} at a time")

    def each_eval(evaluation):
        e, snapshot = evaluation.number - 1, jax.device_get(evaluation.snapshot)
        for store, value in zip(jax.tree.leaves(kept),
                                jax.tree.leaves((snapshot.policy_params, snapshot.obs_stats))):
            store[e] = value
        step, returns = int(evaluation.metrics["env_steps"][0]), evaluation.metrics["eval/task_return"]
        meta["rows"].append([step, round(evaluation.train_s, 2)] + [round(float(r), 3) for r in returns])
        log(f"step {step:>11,}  {seeds * step / max(evaluation.train_s, 1e-9):>10,.0f} "
            f"steps/s  eval {' '.join(f'{r:9.1f}' for r in returns)}  mean {returns.mean():9.1f}")

    meta.setdefault("calls", []).append(dict(call_info or {}, first_eval=program.done))
    ran = loop.run_or_exit(program, on_eval=each_eval, checkpointer=saver,
                           to_save=lambda: ({"demos": meta}, kept), time_budget=time_budget,
                           t_start=t_start)
    if ran.out_of_time:
        log(f"stopping training after {ran.done} evals: the time budget of {time_budget} s is near")
    snapshots = [jax.tree.map(lambda x, e=e: x[e], kept) for e in range(ran.done)]
    return snapshots, meta["rows"], meta["compile_s"], ran.train_s, dict(
        resumed=program.done > 0, complete=ran.complete, calls=_call_spans(meta["calls"], ran.done))


def _call_spans(calls: list, done: int) -> list:
    """Each training call's {device, date, commit} with the evals it ran, [first, end): a
    call ends where the next one resumed, the last where the run stands now."""
    ends = [c["first_eval"] for c in calls[1:]] + [done]
    return [dict({k: v for k, v in c.items() if k != "first_eval"}, evals=[c["first_eval"], end])
            for c, end in zip(calls, ends)]


def choose_for_targets(eval_returns: np.ndarray, targets, also_returns=()):
    """eval_returns [evals, seeds] -> one (eval index, seed) snapshot per target, in the
    targets' order: the unused snapshot whose return lies nearest it (("also", i) for the
    i-th --also program, whose returns are `also_returns`)."""
    return _nearest(_snapshots(eval_returns, also_returns), targets)


def band_check(task: str, targets, means) -> list:
    """Per source: its target, the band's half-width, the pool's mean, and how far outside
    the band the mean lies (0.0 inside)."""
    rows = []
    for target, mean in zip(targets, means):
        width = half_width(task, target)
        rows.append(dict(target=float(target), half_width=width, pool_mean=float(mean),
                         outside_by=max(0.0, abs(float(mean) - target) - width)))
    return rows


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="halfcheetah", choices=TASKS + ("maze",))
    parser.add_argument("--out", required=True, help="folder for the pool, sources and logs")
    parser.add_argument("--steps", type=int, default=None, help="PPO env steps per seed (preset)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--num-evals", type=int, default=20, help="snapshots per seed")
    parser.add_argument("--counts", default=None, help="episodes per source in the pool (20,10,10,10)")
    parser.add_argument("--check-episodes", type=int, default=20, help="episodes per reload check")
    parser.add_argument("--time-budget", type=float, default=None,
                        help="seconds; training stops early to leave time for the rollouts")
    parser.add_argument("--tiny", action="store_true", help="CPU smoke: a few maze updates")
    parser.add_argument("--train-only", action="store_true",
                        help="if training stops early (time budget), exit without making the pool")
    parser.add_argument("--rescore-episodes", type=int, default=0, metavar="N",
                        help="before choosing the sources, score every snapshot again over N "
                             "deterministic episodes (for tasks whose training evals are noisy)")
    parser.add_argument("--eval-batch", type=int, default=0, metavar="N",
                        help="run N chunks, then their evals in one batch (default: "
                             "config.eval_batch)")
    parser.add_argument("--pool-task", default=None, metavar="TASK",
                        help="score the snapshots on TASK and make TASK's pool from them, e.g. "
                             "--task cartpole_swingup --pool-task cartpole_swingup_sparse "
                             "(needs --rescore-episodes; training is the --task's, and resumes "
                             "from its folder)")
    parser.add_argument("--match-table1", action="store_true",
                        help="pick the snapshots nearest the paper's Table 1 returns for the "
                             "pool's task (the sources are then in the paper's order)")
    parser.add_argument("--targets", default=None, metavar="R1,R2,R3,R4",
                        help="pick the snapshots nearest these returns instead")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. total_steps=... (recorded in the json)")
    parser.add_argument("--also", action="append", default=[], metavar="RECORD",
                        help="an earlier PPO cell's fig5 record at the same PPO settings: its "
                             "final policies join the snapshots as candidate sources (needs "
                             "--rescore-episodes; repeatable)")
    return parser


def _config(args, parser):
    """(task, episodes per source, TrainConfig) of the flags, checked before any compile."""
    from agpo_jax import demos as demo_lib
    from agpo_jax.config import TrainConfig, parse_assignments
    from agpo_jax.loop import check_batch
    from agpo_jax.presets import preset

    if args.eval_batch < 0:
        parser.error(f"--eval-batch {args.eval_batch}: give a positive count, or 0 for auto")
    task = "maze" if args.tiny else args.task
    counts = [int(c) for c in args.counts.split(",")] if args.counts else list(demo_lib.POOL_COUNTS)
    values = dict(preset(task), env=task, method="ppo", num_evals=args.num_evals)
    if args.steps:
        values["total_steps"] = args.steps
    if args.tiny:
        values.update(num_envs=16, batch_size=16, num_minibatches=2, unroll_length=10,
                      update_epochs=2, num_eval_envs=4, total_steps=16 * 10 * args.num_evals * 4)
        counts = [3, 2, 2, 2] if not args.counts else counts
    try:
        values.update(parse_assignments(args.set))
    except ValueError as error:
        parser.error(f"--set: {error}")
    config = TrainConfig(**values)
    try:
        check_batch(args.eval_batch or config.eval_batch, config.num_evals)
    except ValueError as error:
        parser.error(f"--eval-batch: {error}")
    return task, counts, config


def _choice(args, parser, task):
    """(the pool's task, the targets the sources are picked by, or None), checked."""
    from agpo_jax import envs

    pool_task = args.pool_task or task
    if args.pool_task:
        try:
            envs.check_name(args.pool_task)
        except ValueError as error:
            parser.error(f"--pool-task: {error}")
        if args.rescore_episodes < 1:
            parser.error("--pool-task: give --rescore-episodes N, so that the snapshots are "
                         f"scored on {args.pool_task}")
    if args.match_table1 and args.targets:
        parser.error("give --match-table1 or --targets, not both")
    if args.match_table1:
        if pool_task not in TABLE1:
            parser.error(f"--match-table1: Table 1 has no row for {pool_task} (its rows: "
                         f"{', '.join(TABLE1)})")
        return pool_task, list(TABLE1[pool_task])
    if args.targets:
        try:
            targets = [float(x) for x in args.targets.split(",")]
        except ValueError:
            targets = []
        if len(targets) != 4:
            parser.error(f"--targets {args.targets}: give four returns, Source 1 first")
        return pool_task, targets
    return pool_task, None


# What must match for another run's policies to count as this preset's: every PPO setting
# and the episode length. A field its record does not name is a difference, since a
# default may have changed since it ran.
def _settings_that_match():
    import dataclasses

    from agpo_jax.config import PPOConfig
    return [f.name for f in dataclasses.fields(PPOConfig)] + ["episode_length"]


def _comparable(value):
    """A setting as JSON gives it back against the config's (a list for a tuple)."""
    return tuple(value) if isinstance(value, list) else value


def also_record(path: str, task: str, config) -> dict:
    """The fig5 record of an earlier PPO cell whose final policies may be sources of this
    run's pool, with "policies_file" added; ValueError names what does not fit."""
    from agpo_jax.config import with_added
    try:
        with open(path) as f:
            record = json.load(f)
    except (OSError, ValueError) as error:
        raise ValueError(f"cannot be read as a JSON record ({error})") from None
    if not isinstance(record, dict) or not record.get("policies"):
        raise ValueError("is not a fig5 cell's record with kept policies (no 'policies' field)")
    if (record.get("task"), record.get("method")) != (task, "ppo"):
        raise ValueError(f"is a {record.get('method')} cell on {record.get('task')}, not PPO "
                         f"on {task}")
    theirs, differ = with_added(record.get("config") or {}), []
    for name in _settings_that_match():
        if name not in theirs:
            differ.append(f"{name} not recorded")
        elif _comparable(theirs[name]) != _comparable(config.get(name)):
            differ.append(f"{name} {theirs[name]} against {config.get(name)}")
    if differ:
        raise ValueError("was trained with other settings than this run's: " + "; ".join(differ))
    policies_file = os.path.join(os.path.dirname(path), record["policies"])
    if not os.path.exists(policies_file):
        raise ValueError(f"names a policies file that is missing: {policies_file}")
    return dict(record, policies_file=policies_file)


def _also(args, parser, task, config) -> list:
    """[(path, record)] of the --also records, checked before any compile."""
    if args.also and args.rescore_episodes < 1:
        parser.error("--also: give --rescore-episodes N, so that its policies are scored as "
                     "this run's snapshots are")
    records = []
    for path in args.also:
        try:
            records.append((path, also_record(path, task, config)))
        except ValueError as error:
            parser.error(f"--also {path}: {error}")
    return records


def _also_programs(records) -> list:
    """Every program of the --also records: dict(policy, seed, env_steps, eval_return, origin)."""
    from agpo_jax.demos import policies

    programs = []
    for path, record in records:
        for k, entry in enumerate(policies.read_header(record["policies_file"])["sources"]):
            loaded = policies.load_policy(record["policies_file"], k)
            programs.append(dict(policy=(loaded.params, loaded.obs_stats),
                                 seed=int(entry.get("seed", k)),
                                 env_steps=int(record["steps"][-1]),
                                 eval_return=float(record["task_return"][-1][k]),
                                 origin=dict(record=path, program=k, commit=record.get("commit"))))
    return programs


def _of_seed(tree, seed: int):
    """One seed's part of a snapshot whose leaves are [seeds, ...]."""
    import jax

    return jax.tree.map(lambda x: x[seed], tree)


def _rescore(env, act, snapshots, seeds: int, episodes: int, episode_length: int, log,
             also=()):
    """([evals, seeds] mean returns of every snapshot over `episodes` fresh episodes, the
    same of each --also program)."""
    import jax

    from agpo_jax.demos import collect

    t = time.time()
    scorer = collect.make_collector(env, act, episodes, episode_length)
    score = lambda policy, seed: float(collect.split_episodes(
        *scorer(policy, jax.random.PRNGKey(seed))).returns.mean())
    rescored = np.array([[score(_of_seed(snapshot, s), e * 97 + s) for s in range(seeds)]
                         for e, snapshot in enumerate(snapshots)])
    also_rescored = np.array([score(p["policy"], 100_003 + i) for i, p in enumerate(also)])
    every = np.concatenate([rescored.ravel(), also_rescored])
    log(f"rescored {every.size} snapshots over {episodes} episodes each in "
        f"{time.time() - t:.0f} s; returns {every.min():.1f} .. {every.max():.1f}")
    return rescored, also_rescored


def _candidate(snapshots, rows, eval_returns, also, also_returns, chosen_id) -> dict:
    """A chosen snapshot, (eval index, seed) of this run or ("also", i): its policy, seed,
    env steps, the return it was chosen by, and where it came from."""
    if chosen_id[0] == "also":
        program = also[chosen_id[1]]
        return dict(program, eval_return=float(also_returns[chosen_id[1]]))
    e, s = chosen_id
    return dict(policy=_of_seed(snapshots[e], s), seed=s, env_steps=rows[e][0],
                eval_return=float(eval_returns[e, s]), origin=dict(eval_index=e, seed=s))


def _roll_out_sources(collector, candidates, key):
    """(each chosen candidate's episodes, best first by these episodes' returns, and the key
    after them). Source 1 is the best by what is rolled out here; the pool keeps that order."""
    import jax

    from agpo_jax.demos import collect

    sources = []
    for candidate in candidates:
        params, stats = candidate["policy"]
        key, sub = jax.random.split(key)
        t = time.time()
        traj = collect.split_episodes(*collector((params, stats), sub))
        sources.append(dict(candidate, params=params, stats=stats, traj=traj,
                            rollout_s=time.time() - t))
    return sorted(sources, key=lambda src: -src["traj"].returns.mean()), key


def _pool_of(sources, counts, log):
    """(obs, actions, source ids, returns, the header's sources) of the first `counts[k]`
    episodes of each source."""
    obs, actions, source_ids, returns, header_sources = [], [], [], [], []
    for k, (src, n) in enumerate(zip(sources, counts)):
        r = src["traj"].returns[:n]
        obs += src["traj"].obs[:n]
        actions += src["traj"].actions[:n]
        source_ids += [k] * n
        returns += r.tolist()
        elsewhere = "record" in src["origin"]
        where = f" of {src['origin']['record']}" if elsewhere else ""
        header_sources.append(dict(
            name=f"Source {k + 1}: PPO seed {src['seed']}{where} at {src['env_steps']:,} env steps",
            mean_return=float(r.mean()), std_return=float(r.std()), episodes=int(n),
            seed=int(src["seed"]), env_steps=int(src["env_steps"]),
            eval_return=src["eval_return"], **({"from": src["origin"]} if elsewhere else {})))
        log(f"Source {k + 1}: seed {src['seed']} at {src['env_steps']:>11,} steps  "
            f"return {r.mean():9.2f} +- {r.std():7.2f} over {n} episodes "
            f"(eval {src['eval_return']:.1f})")
    return obs, actions, source_ids, returns, header_sources


def _check_distinct(sources, counts, tiny: bool, log) -> None:
    means = [src["traj"].returns[:n].mean() for src, n in zip(sources, counts)]
    if all(a > b for a, b in zip(means, means[1:])):
        return
    problem = (f"the chosen sources are not of distinct quality (pool means "
               f"{', '.join(f'{m:.1f}' for m in means)})")
    if not tiny:  # the smoke run trains too little to tell its sources apart
        raise SystemExit(f"make_demos: {problem}; nothing written. Run again with the same "
                         f"--out (training resumes as done) and --rescore-episodes 50, or "
                         f"more seeds.")
    log(f"--tiny: {problem}; written anyway")


def _envs(task: str, pool_task: str):
    """(the env PPO trains on, the env the sources are scored and rolled out on)."""
    from agpo_jax import envs

    env, pool_env = envs.make(task), envs.make(pool_task)
    if (pool_env.observation_size, pool_env.action_size) != (env.observation_size, env.action_size):
        raise SystemExit(f"make_demos: --pool-task {pool_task} observes and acts in other sizes "
                         f"than {task}, whose policies it would roll out")
    return env, pool_env


def _log_bands(pool_task: str, targets, header_sources, log) -> list:
    bands = band_check(pool_task, targets, [src["mean_return"] for src in header_sources])
    for k, band in enumerate(bands):
        where = ("in its band" if not band["outside_by"] else
                 f"outside it by {band['outside_by']:.1f}")
        log(f"Source {k + 1}: {band['pool_mean']:.1f} against {band['target']:g} "
            f"+- {band['half_width']:g}: {where}")
    return bands


def _logger(path):
    """log(text): printed and appended to `path`, flushed, so a killed run keeps its log."""
    log_file = open(path, "a")

    def log(text):
        print(text, flush=True)
        log_file.write(text + "\n")
        log_file.flush()
    return log


def _write_curve(path, rows, seeds: int) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_steps", "train_s"] + [f"return_seed{s}" for s in range(seeds)])
        writer.writerows(rows)


def _save(args, task, sources, counts, policy_header, provenance, log):
    """Writes the pool and the source policies; returns their paths and the sources' header."""
    from agpo_jax import demos as demo_lib
    from agpo_jax.demos import policies

    obs, actions, source_ids, returns, header_sources = _pool_of(sources, counts, log)
    header = dict(env=task, sources=header_sources, **provenance)
    pool_file = os.path.join(args.out, f"{task}_pool.npz")
    demo_lib.save(pool_file, demo_lib.from_trajectories(obs, actions, source_ids, returns, header))
    sources_file = os.path.join(args.out, f"{task}_sources.npz")
    policies.save_policies(sources_file, dict(policy_header, sources=header_sources),
                           [s["params"] for s in sources], [s["stats"] for s in sources])
    return pool_file, sources_file, header_sources


def _record(args, task, config, provenance, rows, status, compile_s, train_s, header_sources,
            rescored, sources, checks, pool_file, sources_file, wall_s, **more) -> dict:
    """The run's JSON record (POOL_TASK_demos.json), with the fields `more` adds."""
    summary = dict(task=task, device=provenance["device"], date=provenance["date"],
                   commit=provenance["commit"], command=provenance["made_by"],
                   config=config.flat(), seeds=args.seeds, compile_s=compile_s, train_s=train_s,
                   resumed=status["resumed"], training_complete=status["complete"],
                   training_calls=status["calls"],
                   env_steps_per_s=args.seeds * rows[-1][0] / max(train_s, 1e-9),
                   final_eval_returns=list(rows[-1][2:]), sources=header_sources,
                   rescore_episodes=args.rescore_episodes,
                   rescored_returns=None if rescored is None else rescored.tolist(),
                   chosen=[s["origin"] for s in sources],
                   reload_check=checks, pool_mb=os.path.getsize(pool_file) / 2**20,
                   sources_mb=os.path.getsize(sources_file) / 2**20, wall_s=wall_s, **more)
    return summary


def _dump(path: str, record: dict) -> None:
    with open(path, "w") as f:
        json.dump(record, f, indent=2, default=lambda x: x.tolist() if hasattr(x, "tolist") else str(x))


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    t_start = time.time()
    task, counts, config = _config(args, parser)
    pool_task, targets = _choice(args, parser, task)
    also_records = _also(args, parser, task, config)

    import jax

    from agpo_jax.demos import collect, policies

    os.makedirs(args.out, exist_ok=True)
    log = _logger(os.path.join(args.out, f"{pool_task}_make_demos.log"))
    device, date = device_kind(), datetime.date.today().isoformat()
    log(f"make_demos {pool_task} on {device}, {date}, commit {commit()}")
    env, pool_env = _envs(task, pool_task)
    snapshots, rows, compile_s, train_s, status = train_snapshots(
        config, env, args.seeds, log, args.time_budget, t_start,
        os.path.join(args.out, f"{task}_progress"), args.eval_batch,
        dict(device=device, date=date, commit=commit()))
    if not status["complete"] and args.train_only:
        log(f"training stopped before its end ({len(rows)} of {config.num_evals} evals done); run "
            f"again with the same --out to go on (the progress is kept in {task}_progress)")
        return None
    _write_curve(os.path.join(args.out, f"{task}_train.csv"), rows, args.seeds)
    episode_length = config.episode_length or env.episode_length
    policy_header = policies.policy_header(pool_task, env, config)
    act = policies.policy_act(policy_header)
    also = _also_programs(also_records)
    eval_returns, rescored, also_returns = np.array([r[2:] for r in rows]), None, ()
    if args.rescore_episodes:
        rescored, also_returns = _rescore(pool_env, act, snapshots, args.seeds,
                                          args.rescore_episodes, episode_length, log, also)
        eval_returns = rescored

    # Roll every source out with one compiled program: params are an argument.
    collector = collect.make_collector(pool_env, act, max(max(counts), args.check_episodes),
                                       episode_length)
    chosen = (choose_for_targets(eval_returns, targets, also_returns) if targets else
              choose_sources(eval_returns, also_returns=also_returns))
    candidates = [_candidate(snapshots, rows, eval_returns, also, also_returns, c) for c in chosen]
    sources, key = _roll_out_sources(collector, candidates, jax.random.PRNGKey(1000 + config.seed))
    _check_distinct(sources, counts, args.tiny, log)
    made_by = command("experiments/make_demos.py", argv)
    provenance = dict(made_by=made_by, device=device, date=date, commit=commit(),
                      ppo_steps_per_seed=int(rows[-1][0]), ppo_seeds=args.seeds)
    pool_file, sources_file, header_sources = _save(args, pool_task, sources, counts,
                                                    policy_header, provenance, log)
    bands = _log_bands(pool_task, targets, header_sources, log) if targets else None

    # The reload check: each source from the file, fresh episodes, the same program.
    checks = policies.reload_check(sources_file, collector, key, args.check_episodes)
    for check in checks:
        log(policies.describe_check(check))
    summary = _record(args, pool_task, config, provenance, rows, status, compile_s, train_s,
                      header_sources, rescored, sources, checks, pool_file, sources_file,
                      time.time() - t_start, trained_on=task, bands=bands,
                      also=[dict(record=path, commit=r.get("commit"), command=r.get("command"))
                            for path, r in also_records],
                      also_rescored_returns=[float(x) for x in also_returns])
    _dump(os.path.join(args.out, f"{pool_task}_demos.json"), summary)
    log(f"wrote {pool_file} ({summary['pool_mb']:.2f} MB) and {sources_file}; "
        f"wall {summary['wall_s']:.0f} s")
    return summary


if __name__ == "__main__":
    main()
