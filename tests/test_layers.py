"""The packages stand in layers, each importing only those below it: the
shared helpers (`data.support`) import nothing of the project; `data` and
`model` (neither imports the other) import them; then `inference`, then
`reports`. So there is no cycle, and any module may use the helpers."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Each layer and what it may import, lowest first.
LAYERS = {
    "data/support": {"data.support"},
    "model": {"data.support", "model"},
    "data": {"data"},
    "inference": {"data", "model", "inference"},
    "reports": {"data", "model", "inference", "reports"},
}


def _imports(path: Path) -> set[str]:
    """The project modules `path` imports, anywhere in it, as `pkg.module`."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mirror_neurons."):
            base = node.module.removeprefix("mirror_neurons.")
            out |= {f"{base}.{a.name}" for a in node.names} if base.count(".") == 0 else {base}
        elif isinstance(node, ast.Import):
            out |= {a.name.removeprefix("mirror_neurons.") for a in node.names
                    if a.name.startswith("mirror_neurons.")}  # fmt: skip
    return out


def _layer(path: Path) -> str:
    rel = path.relative_to(ROOT).as_posix()
    return next(layer for layer in LAYERS if rel.startswith(layer + "/"))


MODULES = sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_a_module_imports_only_from_its_layer_and_those_below(path):
    allowed = LAYERS[_layer(path)]
    wrong = sorted(m for m in _imports(path) if not any(m == a or m.startswith(a + ".")
                                                         for a in allowed))  # fmt: skip
    assert not wrong, f"{path.relative_to(ROOT)} imports {', '.join(wrong)}"


def test_the_layers_cover_every_module():
    every = {p for p in ROOT.glob("*/**/*.py") if p.parts[len(ROOT.parts)] in
             {"data", "model", "inference", "reports"}}  # fmt: skip
    assert every == set(MODULES)
