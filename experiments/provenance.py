"""Where a measured number came from: the commit under test, for every results file."""

from __future__ import annotations

import json
import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the checkout


def read_commit() -> str:
    """The commit of the checkout now: $AGPO_COMMIT when set, else the checkout's short
    hash, with "+dirty" when Python files differ from it (changed or not yet committed), so
    that a record made from uncommitted code does not name a commit that lacks it.

    The variable wins because a copy of the tree on another machine may hold a stale .git,
    which names another commit than the one whose files it holds."""
    named = os.environ.get("AGPO_COMMIT", "").strip()
    if named:
        return named
    here = os.path.dirname(os.path.abspath(__file__))
    found = _git(here, "rev-parse", "--short", "HEAD").strip()
    if not found:
        return "unknown"
    return found + ("+dirty" if code_changed(here) else "")


def commit() -> str:
    """The commit this process started from (read_commit when provenance was first
    imported): a record is written at a run's end, and code edited or committed while it
    ran must not be named as the code it ran."""
    return _AT_START


def code_changed(folder: str) -> bool:
    """Whether the checkout holding `folder` has .py files changed or untracked."""
    lines = _git(folder, "status", "--porcelain", "--untracked-files=all").splitlines()
    return any(line[3:].strip('"').endswith(".py") for line in lines)


def _git(folder: str, *args) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, cwd=folder).stdout
    except OSError:
        return ""


_AT_START = read_commit()


def write_json(path: str, record) -> None:
    """Writes a results record atomically (a temporary file, then a rename), so that a run
    cut off mid-write leaves the previous record whole."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".tmp", "w") as f:
        json.dump(record, f, indent=1)
    os.replace(path + ".tmp", path)


def command(script: str, argv=None) -> str:
    """`python script ARGV` as a record names it (argv None: this process's own arguments):
    a path inside the checkout is written from its root, so the command reruns in any clone
    wherever the run's copy of the tree lay; quoted where the shell needs it."""
    import shlex
    import sys

    def portable(arg: str) -> str:
        flag, eq, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
        if os.path.isabs(value) and (value + os.sep).startswith(ROOT + os.sep):
            value = os.path.relpath(value, ROOT)
        return flag + eq + value

    args = sys.argv[1:] if argv is None else argv
    return shlex.join(["python", script] + [portable(str(a)) for a in args])


def run_header(script: str, argv) -> dict:
    """The date, commit and command of a run as `python script ARGV` (argv None: this
    process's own arguments)."""
    import datetime

    return {"date": datetime.date.today().isoformat(), "commit": commit(),
            "command": command(script, argv)}


def cpu_provenance(script: str, argv) -> dict:
    """run_header with the card of a CPU analysis run."""
    import platform

    return {**run_header(script, argv), "device": f"CPU ({platform.machine()})"}


def device_kind() -> str:
    """The card this process computes on, as JAX names it."""
    import jax

    return str(jax.devices()[0].device_kind)
