"""The package's public face: `reinead.__all__` resolves, each name is documented, `import
reinead` stays light, and every Python example of the README and docs runs as written."""

from __future__ import annotations

import ast
import inspect
import itertools
import re
import subprocess
import sys
from pathlib import Path

import pytest

import reinead
from conftest import SMALL_RUN

ROOT = Path(__file__).resolve().parents[1]
EXTENDING = ROOT / "docs" / "extending.md"
"""Left out: a new attack or defender subclasses the package's inner classes, so that page's examples
import submodules by design, and its own test runs them (tests/test_extending.py)."""
DOCUMENTS = [ROOT / "README.md", *(path for path in sorted((ROOT / "docs").glob("*.md")) if path != EXTENDING)]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


def attribute_docstring(name: str) -> str | None:
    """The string literal right after `name = ...` at the top of reinead's own module, if any."""
    body = ast.parse(inspect.getsource(reinead)).body
    for statement, following in itertools.pairwise(body):
        targets = statement.targets if isinstance(statement, ast.Assign) else (
            [statement.target] if isinstance(statement, ast.AnnAssign) else [])
        if any(isinstance(target, ast.Name) and target.id == name for target in targets) and isinstance(
                following, ast.Expr) and isinstance(following.value, ast.Constant):
            return following.value.value
    return None


@pytest.mark.parametrize("name", reinead.__all__)
def test_public_name_resolves_with_a_docstring(name):
    value = getattr(reinead, name)
    if inspect.isclass(value) or inspect.isfunction(value):
        assert inspect.getdoc(value), name
    else:  # data: an attribute docstring in reinead itself, or one of its documented lazy data
        assert attribute_docstring(name) or reinead._DATA_DOCS.get(name), name


def test_import_does_not_import_torch():
    code = "import sys, reinead; assert reinead.ENV_ID; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def examples() -> list[tuple[str, int, str]]:
    found = []
    for document in DOCUMENTS:
        for number, match in enumerate(BLOCK.finditer(document.read_text(encoding="utf-8"))):
            found.append((document.relative_to(ROOT).as_posix(), number, match.group(1)))
    return found


EXAMPLES = examples()


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, seed_stages):
    """A folder holding `runs/tiny`, a tiny run whose last phase `reinead train` trains (its
    first stages shared with the other tests' `seed_stages`), where the examples run."""
    folder = tmp_path_factory.mktemp("examples")
    run = seed_stages(folder / "runs" / "tiny", overrides=SMALL_RUN)
    settings = [*SMALL_RUN, "online.iterations=1"]
    command = [sys.executable, "-m", "reinead", "train", "--preset", "tiny", "--out", str(run), "--resume",
               *(part for setting in settings for part in ("--set", setting))]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    return folder


def test_there_are_examples():
    assert any(document == "README.md" for document, _, _ in EXAMPLES)


@pytest.mark.parametrize(("document", "number", "code"), EXAMPLES, ids=[f"{d}#{n}" for d, n, _ in EXAMPLES])
def test_example_runs(document, number, code, run_folder):
    assert not re.search(r"(from|import)\s+reinead\.", code), f"{document} example {number} imports a submodule"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=run_folder,
                            timeout=300)
    assert result.returncode == 0, f"{document} example {number}:\n{result.stderr[-3000:]}"
