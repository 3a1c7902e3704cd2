"""The README's example for other JAX agents runs as written."""

import os
import re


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
