"""The package's layering, read from its import statements (every ``import``, also those inside
functions), not from running it.

- The benchmark layer (:mod:`torchtrack.experiments`: the synthetic benchmark, the mocap readers
  and the paper's experiments) is imported by nothing but itself and the command-line faces.
- The benchmark layer imports no command-line face.
- Nothing imports :mod:`torchtrack.run` (the demo's CLI).
- :mod:`torchtrack.optim` imports nothing from :mod:`torchtrack.body`: the searches get the
  body's hierarchy and spreads from their caller.
- No module of the package is over 600 lines.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "torchtrack"
BENCH = "torchtrack.experiments"
#: The command-line faces: ``python -m torchtrack.<face>``; they may import every layer.
FACES = frozenset({"torchtrack.run", "torchtrack.synth", "torchtrack.import", "torchtrack.evaluate",
                   "torchtrack.export.__main__"})


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, as absolute names; ``from a import b`` gives ``a`` and
    ``a.b`` (``b`` may be a submodule)."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            found.add(source)
            found.update(f"{source}.{alias.name}" for alias in node.names)
    return {name for name in found if _within(name, "torchtrack")}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    """module name -> the torchtrack modules it imports, for every module of the package."""
    return {_module_name(p): _imports(p) for p in sorted(ROOT.rglob("*.py"))}


def _violations(graph, importers, imported) -> list[str]:
    return sorted(f"{m} imports {t}" for m, targets in graph.items() if importers(m)
                  for t in targets if imported(t))


def test_the_walker_sees_known_imports(graph):
    # not vacuous: the demo's face asks the benchmark layer for its render, synth wraps it
    assert any(_within(t, BENCH) for t in graph["torchtrack.run"])
    assert any(_within(t, BENCH) for t in graph["torchtrack.synth"])
    assert "torchtrack.body.dofs" in graph["torchtrack.track.optimisers"]
    assert len(graph) > 100


def test_nothing_below_the_faces_imports_the_benchmark_layer(graph):
    below = lambda m: not _within(m, BENCH) and m not in FACES  # noqa: E731
    assert _violations(graph, below, lambda t: _within(t, BENCH)) == []


def test_the_benchmark_layer_imports_no_face(graph):
    assert _violations(graph, lambda m: _within(m, BENCH), lambda t: t in FACES) == []


def test_nothing_imports_the_run_cli(graph):
    assert _violations(graph, lambda m: m != "torchtrack.run", lambda t: _within(t, "torchtrack.run")) == []


def test_optim_imports_nothing_from_body(graph):
    optim = lambda m: _within(m, "torchtrack.optim")  # noqa: E731
    assert _violations(graph, optim, lambda t: _within(t, "torchtrack.body")) == []


def test_no_module_over_600_lines():
    long = {str(p.relative_to(ROOT.parent)): n for p in sorted(ROOT.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > 600}
    assert long == {}
