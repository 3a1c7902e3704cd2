"""The library's layers: no package imports one that imports it back, and the pieces other
JAX agents reuse (detectors, nn) import nothing else of agpo_jax."""

import ast
import os

import agpo_jax

ROOT = os.path.dirname(agpo_jax.__file__)


def _unit(module: str) -> str:
    """agpo_jax.trainer.ppo -> trainer; agpo_jax.cli -> cli."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def import_graph():
    """{unit: units it imports}, from module-level and function-level imports alike."""
    edges = {}
    for folder, _, files in os.walk(ROOT):
        for name in files:
            if not name.endswith(".py"):
                continue
            path = os.path.join(folder, name)
            rel = os.path.relpath(path, os.path.dirname(ROOT))[:-3].replace(os.sep, ".")
            source = _unit(rel.removesuffix(".__init__"))
            for node in ast.walk(ast.parse(open(path).read())):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("agpo_jax"):
                    targets = ([f"agpo_jax.{a.name}" for a in node.names]
                               if node.module == "agpo_jax" else [node.module])
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names if a.name.startswith("agpo_jax.")]
                else:
                    continue
                for target in targets:
                    if _unit(target) != source:
                        edges.setdefault(source, set()).add(_unit(target))
    return edges


def _reachable(edges, start):
    seen, stack = set(), [start]
    while stack:
        for nxt in edges.get(stack.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


def test_no_import_cycle_between_packages():
    edges = import_graph()
    assert {"trainer", "bonuses", "demos", "methods"} <= set(edges)  # the graph was read
    cycles = sorted((a, b) for a in edges for b in edges[a] if a in _reachable(edges, b))
    assert cycles == []


def test_reusable_layers_stand_alone():
    edges = import_graph()
    assert edges.get("detectors", set()) == set()
    assert edges.get("nn", set()) == set()
    assert "trainer" not in _reachable(edges, "bonuses")
    assert "trainer" not in _reachable(edges, "demos")


def test_the_config_imports_no_registry_and_the_library_no_command_line():
    edges = import_graph()
    # The dataclass is the bottom layer: envs and demos are checked by agpo_jax.resolve.
    assert edges.get("config", set()) == set()
    assert {"envs", "demos"} <= edges["resolve"]
    # The Python API and the harnesses' library run through agpo_jax.runs, not the CLI.
    assert "cli" not in _reachable(edges, "api") and "cli" not in _reachable(edges, "runs")
