"""The house's floors: a module imports only from floors below its own (or its own package), never
up and never in a circle, and no source file grows past 400 lines (issue 17's structure)."""

import ast
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "src" / "reinead"
FLOORS = [
    {"errors"},
    {"config", "io", "progress", "distributed", "memory", "autograd", "events"},
    {"world"},
    {"models"},
    {"tasks"},
    {"env", "rollout"},
    {"defenses"},
    {"attacks"},
    {"train"},
    {"eval"},
    {"bench"},
    {"cli"},
    {"registration"},
    {"__main__", "__init__"},
]
"""From the ground up; the README's map draws the same floors."""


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


def test_no_source_file_is_over_400_lines():
    long = {str(path.relative_to(SOURCE)): n for path in SOURCE.rglob("*.py")
            if (n := len(path.read_text().splitlines())) > 400}
    assert long == {}
