"""Shared fixtures. GPU tests are marked `gpu` and skipped only where jax sees no GPU."""

import json
import os
import shutil
import subprocess
import tempfile

import numpy as np
import pytest

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# One persistent compilation cache per test session, fresh each time (so nothing stale
# carries over from another checkout). Many tests, and the CLI and script subprocesses
# they start (which inherit the variable), compile the same small maze programs; on a
# 2-core CI machine each compile costs 5-10 s, and a hit costs about 1 s. Under pytest-xdist
# (`make test` runs 2 workers) the controller loads this file first, so its workers inherit
# the variable and share the one cache; only the controller removes it.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="agpo-jax-cache-")

# Most of the CPU suite's time is XLA compiling small programs that then run for a moment.
# At LLVM's optimisation level 0 those compiles take about half as long (measured:
# two fig5/trainer tests in 37 s instead of 68 s), while long programs run about 4x slower
# and round differently. So the suite compiles at
# level 0, its subprocesses too (they inherit XLA_FLAGS).
# AGPO_TEST_XLA_OPT=default keeps XLA's default everywhere; a GPU machine keeps it too, so
# that GPU timings stay what a user sees.
FAST_COMPILE_FLAG = "--xla_backend_optimization_level=0"
if (os.environ.get("AGPO_TEST_XLA_OPT", "fast") == "fast" and not os.path.exists("/dev/nvidiactl")
        and "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", "")):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_COMPILE_FLAG).strip()


def xla_env(**extra) -> dict:
    """os.environ for a subprocess, with `extra` set and XLA_FLAGS keeping this suite's flags
    (extra["XLA_FLAGS"] is added to them, not put in their place)."""
    flags = " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), extra.pop("XLA_FLAGS", "")) if f)
    return dict(os.environ, **extra, XLA_FLAGS=flags)


def run_for_result(args, env, timeout, cwd=None):
    """Runs `args` as a subprocess and returns the JSON of the last line it prints that
    starts with "RESULT "; fails the test with its stderr's tail if there is none."""
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=timeout, cwd=cwd)
    lines = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stderr[-3000:]
    return json.loads(lines[-1][7:])


# jax is imported only now, after XLA_FLAGS above is set.
import jax  # noqa: E402


def _has_gpu() -> bool:
    try:
        return len(jax.devices("gpu")) > 0
    except RuntimeError:
        return False


def pytest_sessionfinish(session, exitstatus):
    if _OWN_CACHE:
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    # The longest tests (marked `slow`) go first: with `make test`'s work-stealing workers
    # the run then ends on short tests, and no worker waits alone on a long one at the end.
    items.sort(key=lambda item: "slow" not in item.keywords)
    if _has_gpu():
        return
    skip_gpu = pytest.mark.skip(reason="needs a GPU (run on the device machine)")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip_gpu)


def anomaly_datasets():
    """(name, x, is_outlier) for parity tests: planted-outlier mixtures and two real sets."""
    from sklearn.datasets import load_breast_cancer, load_wine

    rng = np.random.default_rng(0)
    sets = []
    inliers = np.concatenate([rng.normal(0, 1, (450, 6)), rng.normal(5, 1, (450, 6))])
    outliers = rng.uniform(-6, 11, (100, 6))
    sets.append(("mixture", np.concatenate([inliers, outliers]), np.r_[np.zeros(900), np.ones(100)]))
    data = load_breast_cancer()
    x, y = data.data, data.target  # 1 = benign (inlier class)
    keep = np.r_[np.flatnonzero(y == 1), np.flatnonzero(y == 0)[:40]]
    x = (x[keep] - x[keep].mean(0)) / x[keep].std(0)
    sets.append(("breast_cancer", x, (y[keep] == 0).astype(float)))
    data = load_wine()
    x, y = data.data, data.target
    keep = np.r_[np.flatnonzero(y == 1), np.flatnonzero(y != 1)[::6]]
    x = (x[keep] - x[keep].mean(0)) / x[keep].std(0)
    sets.append(("wine", x, (y[keep] != 1).astype(float)))
    return [(n, a.astype(np.float32), b) for n, a, b in sets]
