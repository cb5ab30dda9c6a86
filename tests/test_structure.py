"""The house's floors: a module imports only from floors below its own (or its own package), never
up and never in a circle, and no source file grows past 300 lines (one concept a module, as
STYLE.md asks)."""

import ast
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "src" / "reinead"
FLOORS = [
    {"errors"},
    {"config", "io", "progress", "distributed", "memory", "autograd", "events", "streams"},
    {"world"},
    {"models"},
    {"tasks"},
    {"env", "rollout"},
    {"defenses"},
    {"attacks"},
    {"train"},
    {"eval"},
    {"pipeline"},
    {"bench"},
    {"cli"},
    {"registration"},
    {"__main__", "__init__"},
]
"""From the ground up; docs/architecture.md draws the same floors."""
MOST_LINES = 300
STILL_TO_SPLIT: set[str] = set()
"""Files over MOST_LINES being split into modules of their own jobs, held meanwhile to the old
limit of 400 lines; a file leaves the set once it is split."""
JUDGING_READS_OF_TRAINING = {
    "run_config": "the run's settings, which an evaluation config holds",
    "trained": "a trained run and the baselines' models, as the defenders use them",
    "surrogate": "the transfer attack's surrogate, trained once on first use and kept for the process",
}
"""The only modules of the training floor the evaluation imports (`eval/` judges trained
defenders; `pipeline/` trains what they need), each with its reason."""


def floor(module: str) -> int:
    return next(index for index, names in enumerate(FLOORS) if module in names)


def imports(path: Path) -> set[str]:
    """The top-level reinead modules or packages this file imports, wherever the import stands."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
            [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
        found |= {name.split(".")[1] for name in names if name.startswith("reinead.")}
    return found


def test_no_import_runs_up_the_house():
    upward = []
    for path in SOURCE.rglob("*.py"):
        own = path.relative_to(SOURCE).parts[0].removesuffix(".py")
        upward += [f"{path.relative_to(SOURCE)} imports reinead.{name}" for name in imports(path)
                   if name != own and floor(name) >= floor(own)]
    assert upward == []


def test_the_evaluation_trains_nothing():
    """No module of eval/ imports a training module (the stages, the baselines' recipes, a phase)
    beyond `JUDGING_READS_OF_TRAINING`."""
    found = set()
    for path in (SOURCE / "eval").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
                [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
            found |= {(path.name, name) for name in names if name.startswith("reinead.train")}
    assert found, "the rule reads no import of the training floor: is eval/ where it was?"
    assert sorted((file, name) for file, name in found
                  if name.removeprefix("reinead.train.") not in JUDGING_READS_OF_TRAINING) == []


def module_name(path: Path) -> str:
    """`reinead.world.render` of src/reinead/world/render.py; a package's __init__.py is the package."""
    parts = ("reinead", *path.relative_to(SOURCE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_type_checking(test: ast.expr) -> bool:
    """`if TYPE_CHECKING:` or `if typing.TYPE_CHECKING:`, whose imports never run."""
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def import_time_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """The import statements that run when the module is imported: not those inside a function
    (they run when it is called) or under `if TYPE_CHECKING:` (never run)."""
    found, pending = [], [tree]
    while pending:
        node = pending.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            continue
        elif isinstance(node, ast.If) and is_type_checking(node.test):
            pending += node.orelse
        else:
            pending += ast.iter_child_nodes(node)
    return found


def import_graph() -> dict[str, set[str]]:
    """Each reinead module and the reinead modules it imports when it is imported (`from
    package import module` names the module, `from module import name` the module)."""
    paths = {module_name(path): path for path in SOURCE.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in import_time_imports(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets |= {alias.name for alias in node.names}
                continue
            base = node.module or ""
            if node.level:  # relative: from the package, one level up per dot past the first
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                targets.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in paths else base)
        graph[name] = {target for target in targets if target in paths and target != name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while not component or component[-1] != node:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def test_the_import_graph_sees_through_type_checking_and_functions():
    tree = ast.parse("from typing import TYPE_CHECKING\nimport reinead.errors\nif TYPE_CHECKING:\n"
                     "    import reinead.world\nelse:\n    import reinead.io\ndef later():\n    import reinead.eval\n")
    assert [node.names[0].name for node in import_time_imports(tree)
            if node.names[0].name.startswith("reinead")] == ["reinead.io", "reinead.errors"]
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_graph()["reinead.cli"] >= {"reinead.cli.runs", "reinead.errors"}


def test_no_import_circle_at_import_time():
    """No reinead module imports, at import time, a module that imports it back (however many
    modules lie between); imports inside functions or under TYPE_CHECKING do not count."""
    assert circles(import_graph()) == []


def test_no_source_file_is_over_300_lines():
    lengths = {str(path.relative_to(SOURCE)): len(path.read_text().splitlines()) for path in SOURCE.rglob("*.py")}
    long = {path: n for path, n in lengths.items() if n > (400 if path in STILL_TO_SPLIT else MOST_LINES)}
    assert long == {}
    assert sorted(path for path in STILL_TO_SPLIT if lengths.get(path, 0) <= MOST_LINES) == [], \
        "split already: take it off STILL_TO_SPLIT"
