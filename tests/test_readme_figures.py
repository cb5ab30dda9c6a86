"""The README's summary quotes a committed report: every figure it gives of the demo is the
figure of `results/demo/results.md` (the report `reinead demo` wrote, committed beside its
config), so a re-run demo whose numbers move fails here until the README says the new ones."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "results" / "demo" / "results.md"


def tables(text: str) -> list[dict[str, dict[str, str]]]:
    """The report's markdown tables in order, each as row name -> column header -> cell."""
    found = []
    for block in re.findall(r"(?:^\|.*\|\n)+", text, flags=re.MULTILINE):
        rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in block.strip().splitlines()]
        header, body = rows[0], rows[2:]
        found.append({row[0]: dict(zip(header[1:], row[1:], strict=True)) for row in body})
    return found


def figure(cell: str) -> str:
    """A cell's leading figure: "20.6 ± 2.9 [13, 32]" -> "20.6"."""
    return cell.split()[0]


def summary() -> str:
    text = (ROOT / "README.md").read_text()
    return " ".join(text[text.index("## Results in brief"):text.index("## Layout")].split())


def test_the_readme_quotes_the_committed_demo_report():
    expected, worst_draw = tables(REPORT.read_text())[:2]  # the paper's region: expected, then worst draw
    usp = "USP (adaptive)"
    quoted = {  # what the summary says, in its words, and the report's cell it must equal
        "its mean actions judged once, {} % ASR under USP": expected["rein_ead"][usp],
        "at {} % clean accuracy": expected["rein_ead"]["Acc (%)"],
        "(undefended {}, broken by USP on every scene)": expected["undefended"]["Acc (%)"],
        "uniform actions of its perception model, {} %": expected["rein_ead_random"][usp],
        "(worst draw {};": worst_draw["rein_ead_random"][usp],
        "the hand-made sweeps {} and": expected["rein_ead_sweep"][usp],
        "and {}. The sided variant": expected["rein_ead_sided_sweep"][usp],
        "reads {} % expected": expected["rein_ead_sided†"][usp],
        "and {} % on its worst draw": worst_draw["rein_ead_sided†"][usp],
        "uniform actions of its own perception model {}": expected["rein_ead_sided_random†"][usp],
    }
    text = summary()
    for words, cell in quoted.items():
        assert words.format(figure(cell)) in text, f"README's summary lacks: {words.format(figure(cell))}"
    assert figure(expected["undefended"][usp]) == "100.0"
    assert "[31, 54]" in text and "[31, 54]" in expected["rein_ead"][usp]
