"""The dependency rule of docs/architecture.md, checked on every import in the package
(module level and inside functions): a layer imports only from the layers below it."""

import ast
from pathlib import Path

import hydromodal

ROOT = Path(hydromodal.__file__).parent

#: layer of each top-level module or package; lower numbers are lower layers
LAYER = {
    "errors": 0, "config": 0, "paths": 0, "faults": 0, "jsonsafe": 0, "typed": 0,
    "__init__": 0,
    "analysis": 1,
    "control": 2, "plant": 2,
    "rig": 3,
    "runtime": 4,
    "tuning": 5, "ema": 5, "ui": 5,
    "cli": 6,  # the command line
}


def _top(path: Path) -> str:
    rel = path.relative_to(ROOT)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and \
                node.module.startswith("hydromodal."):
            yield node.lineno, node.module.split(".")[1]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("hydromodal."):
                    yield node.lineno, a.name.split(".")[1]


def test_every_module_has_a_layer():
    tops = {_top(p) for p in ROOT.rglob("*.py")}
    assert tops <= set(LAYER), sorted(tops - set(LAYER))


def test_imports_go_down_the_layers():
    bad = []
    for p in sorted(ROOT.rglob("*.py")):
        me = _top(p)
        for line, other in _imports(p):
            if other == me or other not in LAYER:
                continue
            lo, hi = LAYER[other], LAYER[me]
            # down the layers, the foundation from anywhere; the application groups
            # (tuning, ema, ui) do not import each other
            if lo < hi or lo == 0:
                continue
            bad.append(f"{p.relative_to(ROOT)}:{line} ({me}, layer {hi}) imports {other} "
                       f"(layer {lo})")
    assert not bad, "\n".join(bad)
