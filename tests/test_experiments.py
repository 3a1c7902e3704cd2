"""The experiment scripts run in tiny configurations on CPU, so that they cannot rot."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))

TINY = ["--set", "num_envs=8", "--set", "batch_size=8", "--set", "num_minibatches=2",
        "--set", "unroll_length=5", "--set", "update_epochs=1", "--set", "num_evals=2",
        "--set", "num_eval_envs=2", "--set", "n_trees=5", "--set", "buffer_size=64",
        "--set", "buffer_insert=16", "--set", "policy_hidden=8", "--set", "value_hidden=8"]


def test_fig5_records_a_cell_then_skips_it(tmp_path, capsys):
    import fig5
    argv = ["--task", "maze", "--method", "agpo-iforest", "--seeds", "2", "--steps", "320",
            "--results", str(tmp_path)] + TINY
    record = fig5.main(argv)
    assert record["seeds"] == 2 and len(record["task_return"]) == 2
    assert len(record["task_return"][0]) == 2 and record["gpu_minutes"] > 0
    with open(tmp_path / "maze__agpo-iforest.json") as f:
        assert json.load(f)["config"]["detector"] == "iforest"
    assert fig5.main(argv) is None and "already recorded" in capsys.readouterr().out


@pytest.mark.slow
def test_bench_train_tiny_runs(tmp_path):
    out = tmp_path / "bench.md"
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bench_train.py"),
                           "--tiny", "--rows", "raw,agpo_svm,agpo_if_5", "--out", str(out)],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = out.read_text()
    for row in ("raw", "agpo_svm", "agpo_if_5"):
        assert f"| {row} |" in table
    assert "failed" not in table


def test_bench_detectors_tiny_runs(tmp_path):
    out = tmp_path / "det.md"
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bench_detectors.py"),
                           "--sizes", "500", "--trees", "5", "--svm-samples", "64", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| iforest | 500 |" in out.read_text()
