"""The README's example for other JAX agents runs as written."""

import os
import re

import pytest


def test_readme_detector_example_runs():
    with open(os.path.join(os.path.dirname(__file__), "..", "README.md")) as f:
        text = f.read()
    section = text[text.index("## The detectors in your own JAX agent"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert code.count("\n") <= 16
    exec(compile(code, "README.md", "exec"), {})


def test_readme_opens_with_the_two_commands():
    with open(os.path.join(os.path.dirname(__file__), "..", "README.md")) as f:
        head = "".join(f.readlines()[:5])
    assert "make train" in head and "make test" in head


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    import numpy as np
    with open(os.path.join(os.path.dirname(__file__), "..", "README.md")) as f:
        text = f.read()
    section = text[text.index("## From Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    result, act = scope["result"], scope["act"]
    assert len(result.metrics) == 2 and os.path.isdir(tmp_path / "runs/python_example/checkpoints")
    obs = np.random.default_rng(0).uniform(0, 1, (5, 2)).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(act(obs)), np.asarray(result.policy(obs)))
    assert np.asarray(act(obs)).shape == (5, 2)
    assert len(capsys.readouterr().out.strip().splitlines()) >= 3  # two evals and the print
