"""Names, in each result record made before records named it, the demo pool it learned from.

    python experiments/analysis/stamp_pools.py          # stamps experiments/results/**/*.json

A record of a demo-using method (ppo_bc, pofd, agpo) whose config took the task's shipped
pool gets `"demos": {"file", "sha256", "from"}`: the hash of the pool file as it stood at
the record's own commit (`git show COMMIT:agpo_jax/data/<pool>.npz`), which is what
fig5.py now writes for every new cell. Records that already name their demos, that used
a --demos file, or whose commit is not in this history are left as they are (and listed).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [ROOT, os.path.join(ROOT, "experiments")]
DEMO_METHODS = ("ppo_bc", "pofd", "agpo")


def pool_at(commit: str, relpath: str):
    """The sha256 of the file at `commit`, or None if git has no such file there."""
    shown = subprocess.run(["git", "show", f"{commit}:{relpath}"], capture_output=True, cwd=ROOT)
    return hashlib.sha256(shown.stdout).hexdigest() if shown.returncode == 0 else None


def main():
    from agpo_jax.demos import pool_name
    from provenance import write_json

    stamped, left = 0, []
    for path in sorted(glob.glob(os.path.join(ROOT, "experiments", "results", "**", "*.json"),
                             recursive=True)):
        with open(path) as f:
            record = json.load(f)
        if not isinstance(record, dict) or "config" not in record or "method" not in record:
            continue
        if record["method"].split("-")[0] not in DEMO_METHODS or "demos" in record:
            continue
        config, rel = record["config"], os.path.relpath(path, ROOT)
        if config.get("demos"):
            left.append(f"{rel}: learned from --demos {config['demos']}")
            continue
        commit = record.get("commit", "")
        at_commit = lambda name: pool_at(commit, f"agpo_jax/data/{name}_pool.npz") is not None
        pool = f"agpo_jax/data/{pool_name(config['env'], at_commit)}_pool.npz"
        digest = pool_at(commit, pool)
        if digest is None:
            left.append(f"{rel}: {pool} not found at commit {record.get('commit')}")
            continue
        record["demos"] = {"file": pool, "sha256": digest,
                           "from": f"git show {record['commit']}:{pool}"}
        write_json(path, record)
        stamped += 1
    print(f"stamped {stamped} records")
    for line in left:
        print("left:", line)


if __name__ == "__main__":
    main()
