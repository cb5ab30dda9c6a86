"""The report's figures show all their words: every text of a figure lies inside it."""

import matplotlib.pyplot as plt
import pytest
from matplotlib.text import Text

from reinead.defenses.registry import DEFENSES
from reinead.eval.grid import DefenderResult
from reinead.eval.report import accuracy_per_step_figure


def texts_outside(figure: plt.Figure) -> list[str]:
    """The visible texts of `figure` whose drawn extent passes its edge (by more than a pixel)."""
    figure.canvas.draw()
    renderer, edge = figure.canvas.get_renderer(), figure.bbox
    outside = []
    for text in figure.findobj(Text):
        if text.get_visible() and text.get_text():
            box = text.get_window_extent(renderer)
            if box.x0 < edge.x0 - 1 or box.y0 < edge.y0 - 1 or box.x1 > edge.x1 + 1 or box.y1 > edge.y1 + 1:
                outside.append(text.get_text())
    return outside


@pytest.mark.parametrize(("defenders", "attack"), [(["undefended", "rein_ead"], "eot"),
                                                    (list(DEFENSES), "full_pipeline")])
def test_accuracy_per_step_keeps_its_title_and_legend_inside(defenders, attack):
    """The title names the attack and the legend every defender, all of the paper's tables included."""
    results = {name: DefenderResult(0.9, [0.9, 0.8, 0.85], attacked_accuracy_per_step={attack: [0.1, 0.4, 0.6]},
                                    scenes=20) for name in defenders}
    figure = accuracy_per_step_figure(results, attack)
    try:
        assert texts_outside(figure) == []
        assert attack in figure.axes[0].get_title()
    finally:
        plt.close(figure)
