"""Where a measured number came from: the commit under test, for every results file."""

from __future__ import annotations

import json
import os
import subprocess


def commit() -> str:
    """The commit under test: $AGPO_COMMIT when set, else the checkout's short hash.

    The variable wins because a copy of the tree on another machine may hold a stale .git,
    which names another commit than the one whose files it holds."""
    named = os.environ.get("AGPO_COMMIT", "").strip()
    if named:
        return named
    try:
        found = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                               text=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    except OSError:
        found = ""
    return found or "unknown"


def write_json(path: str, record) -> None:
    """Writes a results record atomically (a temporary file, then a rename), so that a run
    cut off mid-write leaves the previous record whole."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".tmp", "w") as f:
        json.dump(record, f, indent=1)
    os.replace(path + ".tmp", path)


def run_header(script: str, argv) -> dict:
    """The date, commit and command of a run as `python script ARGV` (argv None: this
    process's own arguments)."""
    import datetime
    import sys

    args = sys.argv[1:] if argv is None else argv
    return {"date": datetime.date.today().isoformat(), "commit": commit(),
            "command": f"python {script} " + " ".join(args)}


def cpu_provenance(script: str, argv) -> dict:
    """run_header with the card of a CPU analysis run."""
    import platform

    return {**run_header(script, argv), "device": f"CPU ({platform.machine()})"}


def device_kind() -> str:
    """The card this process computes on, as JAX names it."""
    import jax

    return str(jax.devices()[0].device_kind)
