"""The tables of several training runs side by side (`reinead pool`): each figure's mean and spread
across runs.

One training run is one draw of what training makes, and a table of one run conditions every
interval on it (the lead of the learned policy over uniform actions has moved by up to 16 points
between training runs). Given the report folders of several runs (`reinead evaluate` or `reinead
demo`, other training seeds), this table gives, per defender and column, the mean over the runs,
their standard deviation and their range; `reinead compare` pools the same reports scene by scene.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from pathlib import Path

from reinead.errors import ConfigError
from reinead.eval.report import footnotes, ordered_attacks, table_name
from reinead.eval.scoring import ADAPTIVE_WORST

CLEAN_COLUMN = "clean"
VIEW_AVERAGE = "clean, softmax average of its views"
"""A moving classifier's clean accuracy had it averaged the backbone's softmax over its views
(`DefenderResult.view_average_accuracy`), what its fused answer (`CLEAN_COLUMN`) is read against."""
WORST_DRAW = ADAPTIVE_WORST + ", worst draw"


def load_figures(folder: Path) -> dict[str, dict[str, float]]:
    """A report's figures by defender and column: clean accuracy (and the softmax average of its
    views, where kept), each column's expected ASR, and the adaptive worst case on the worst draw
    where the defender was judged on several."""
    file = folder / "results.json"
    if not file.is_file():
        raise ConfigError(f"{folder} holds no evaluation report (results.json of reinead evaluate or demo)")
    defenders = json.loads(file.read_text()).get("defenders")
    if not isinstance(defenders, dict) or not all("asr" in figures for figures in defenders.values()):
        raise ConfigError(f"{file} has no defenders' ASR: is it a classification report of reinead evaluate or demo?")
    return {name: {CLEAN_COLUMN: figures["clean_accuracy"],
                   **({VIEW_AVERAGE: figures["view_average_accuracy"]}
                      if figures.get("view_average_accuracy") is not None else {}), **figures["asr"],
                   **({WORST_DRAW: figures["asr_any_draw"][ADAPTIVE_WORST]}
                      if ADAPTIVE_WORST in figures.get("asr_any_draw", {}) else {})}
            for name, figures in defenders.items()}


def spread(values: Sequence[float]) -> str:
    """Mean ± standard deviation over the runs, their range in brackets, in percent."""
    low, high = min(values), max(values)
    deviation = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{100 * statistics.mean(values):.1f} ± {100 * deviation:.1f} [{100 * low:.1f}, {100 * high:.1f}]"


def across_runs(folders: Sequence[Path]) -> str:
    """The markdown table of the defenders every report judged, each figure's mean, std and range
    over the reports' training runs (a cell is empty where some report lacks the figure)."""
    if len(folders) < 2:
        raise ConfigError("pool takes the reports of at least two training runs")
    runs = [load_figures(folder) for folder in folders]
    defenders = [name for name in runs[0] if all(name in run for run in runs)]
    if not defenders:
        raise ConfigError("the reports judged no defender in common")
    found = list(dict.fromkeys(column for name in defenders for column in runs[0][name]))
    columns = [CLEAN_COLUMN, *([VIEW_AVERAGE] if VIEW_AVERAGE in found else []),
               *ordered_attacks([c for c in found if c not in (CLEAN_COLUMN, VIEW_AVERAGE, WORST_DRAW)]),
               *([WORST_DRAW] if WORST_DRAW in found else [])]

    def cell(name: str, column: str) -> str:
        values = [run[name].get(column) for run in runs]
        return "" if None in values else spread(values)

    lines = [f"Mean ± std [min, max] over {len(runs)} training runs (%): "
             + ", ".join(str(folder) for folder in folders) + "\n",
             "| defender | " + " | ".join(columns) + " |", "| --- |" + " ---: |" * len(columns)]
    lines += [f"| {table_name(name)} | " + " | ".join(cell(name, column) for column in columns) + " |"
              for name in defenders]
    return "\n".join(lines) + "\n" + footnotes(defenders)
