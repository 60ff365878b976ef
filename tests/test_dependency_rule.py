"""The dependency rule of docs/architecture.md, checked on every import in the package
(module level and inside functions): a layer imports only from the layers below it."""

import ast
from pathlib import Path

import hydromodal

ROOT = Path(hydromodal.__file__).parent

#: layer of each top-level module or package; lower numbers are lower layers
LAYER = {
    "errors": 0, "config": 0, "paths": 0, "faults": 0, "jsonsafe": 0, "keyed": 0, "typed": 0,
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


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = ("hydromodal", *rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_lines(tree: ast.AST) -> set[int]:
    """Lines inside ``if TYPE_CHECKING:`` blocks (imports for annotations only)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for sub in node.body:
                out.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return out


def _runtime_imports(path: Path, modules: set[str]):
    """``(line, module)`` of every import that runs (module level or inside a function;
    not the annotation-only ones), resolved to a module of the package."""
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_lines(tree)
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and \
                node.module.startswith("hydromodal"):
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("hydromodal")]
        for n in names:
            if n in modules:
                yield node.lineno, n
                if isinstance(node, ast.ImportFrom) and n != node.module:
                    break  # ``from pkg import module``: the module, not pkg itself


def test_nothing_above_rig_imports_the_twin():
    """Above ``rig/`` a rig is asked of ``rig.factory`` and used through ``Rig``: no
    runtime, tuning, EMA, panel or command-line module names the twin's module."""
    modules = {_module(p) for p in ROOT.rglob("*.py")}
    bad = []
    for p in sorted(ROOT.rglob("*.py")):
        if LAYER[_top(p)] <= LAYER["rig"]:
            continue
        for line, m in _runtime_imports(p, modules):
            if m in ("hydromodal.rig.simulated", "hydromodal.rig.simulated_group"):
                bad.append(f"{p.relative_to(ROOT)}:{line} imports {m}")
    assert not bad, "\n".join(bad)


def test_no_import_circles_within_a_package():
    """No two modules of one package import each other, directly or around a circle
    (annotation-only imports under ``TYPE_CHECKING`` do not count)."""
    modules = {_module(p) for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for p in ROOT.rglob("*.py"):
        me = _module(p)
        top = me.split(".")[1] if "." in me else ""
        graph[me] = {m for _, m in _runtime_imports(p, modules)
                     if m != me and m.split(".")[1:2] == [top]
                     and not me.startswith(m + ".")}  # a module's own package __init__
    circles = []
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                circles.append(" -> ".join([*stack[stack.index(n):], n]))
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert not circles, "\n".join(circles)
