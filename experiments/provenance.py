"""Where a measured number came from: the commit under test, for every results file."""

from __future__ import annotations

import os
import subprocess


def commit() -> str:
    """The checkout's short hash; $AGPO_COMMIT where the tree travelled without .git (the device)."""
    try:
        found = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                               text=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    except OSError:
        found = ""
    return found or os.environ.get("AGPO_COMMIT", "unknown")
