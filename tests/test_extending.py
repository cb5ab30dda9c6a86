"""docs/extending.md runs as written: its toy attack and toy defender, each a file outside the
package, register by name and go through the evaluation grid on a tiny trained run."""

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

from reinead.attacks import ATTACKS
from reinead.defenses.parts import DefenseParts
from reinead.defenses.registry import DEFENSES, create_defense
from reinead.errors import ConfigError
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "extending.md"


def guide_files() -> dict[str, str]:
    """The guide's Python blocks by the file name each names on its first line (`# name.py`)."""
    blocks = re.findall(r"^```python\n(.*?)^```$", GUIDE.read_text(), flags=re.DOTALL | re.MULTILINE)
    files = {}
    for block in blocks:
        first, _, rest = block.partition("\n")
        assert re.fullmatch(r"# \w+\.py", first), f"a Python block of {GUIDE.name} does not name its file: {first}"
        files[first[2:]] = rest
    return files


@pytest.fixture
def guide_modules(tmp_path):
    """The guide's files written to a folder outside the package and importable from it; afterwards
    the registries and the import path as they were, so no other test sees the toys."""
    attacks, defenses = dict(ATTACKS), dict(DEFENSES)
    for name, text in guide_files().items():
        (tmp_path / name).write_text(text)
    sys.path.insert(0, str(tmp_path))
    try:
        yield tmp_path
    finally:
        sys.path.remove(str(tmp_path))
        for module in [name for name in sys.modules if name.startswith("toy_")]:
            del sys.modules[module]
        ATTACKS.clear()
        ATTACKS.update(attacks)
        DEFENSES.clear()
        DEFENSES.update(defenses)


def test_the_guides_blocks_are_its_three_files_and_lint_clean(tmp_path):
    files = guide_files()
    assert list(files) == ["toy_attack.py", "toy_defense.py", "toy_evaluation.py"]
    pytest.importorskip("ruff")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    config = GUIDE.parent.parent / "pyproject.toml"
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "--config", str(config), str(tmp_path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout


def test_the_guides_attack_and_defender_run_through_the_evaluation(guide_modules, trained_run):
    trained, defenses = trained_run
    parts = DefenseParts(defenses["undefended"].body, trained.defender, freeze_segmenter(PatchSegmenter(8)))
    toys = importlib.import_module("toy_evaluation")
    assert ATTACKS["view_mean"].threat == "white_box"
    assert list(DEFENSES)[-3:] == ["rein_ead_sided", "blur", "blur_segmented"]  # after the paper's, in order
    assert DEFENSES["blur"].stages == () and DEFENSES["blur_segmented"].stages == ("segmenter",)
    results = toys.toy_evaluation(parts, scenes=6)
    assert list(results) == ["undefended", "blur", "blur_segmented"]
    for result in results.values():
        assert result.scenes == 6 and 0.0 <= result.asr["view_mean"] <= 1.0
        assert len(result.attack_objective["view_mean"]) == 3  # before each of the 2 steps and after the last
    assert create_defense("blur", parts).radius == 1
    with pytest.raises(ConfigError, match="the blur's radius must be at least 1, got 0"):
        create_defense("blur", parts, radius=0)
    with pytest.raises(ConfigError, match="defender blur has no parameter sigma; it takes radius"):
        create_defense("blur", parts, sigma=1.0)
    with pytest.raises(ConfigError, match="defender blur_segmented needs the trained segmenter"):
        create_defense("blur_segmented", DefenseParts(parts.body, parts.defender))
