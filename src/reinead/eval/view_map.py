"""The view map: over a grid of states of the feasible region, how much of the patch is in sight and
how often a single clean view is judged right. It tells what a policy can buy in a region: the
states where the patch is out of sight *and* the object is recognised are where a good policy
goes (in the paper's classification region, yaw +-90 at pitch 45: the patch edge-on, the
backbone right on most scenes; the top view hides the patch too, but the object with it).
Where patches sit on either side (`world.patch_placement` random) the patch's share is taken with
each scene's yaw turned towards its own patch's side (positive yaw: towards the patch), so the map
shows that the views hiding it lie on the other side, whichever side that is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from reinead.defenses.base import Defense
from reinead.eval.cells import CLEAN
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import DefenderResult
from reinead.io import write_atomically
from reinead.world.dynamics import OrbitDynamics


@dataclass(frozen=True)
class ViewMap:
    """Per state of a yaws x pitches grid (arrays P x Y): the patch's visible share of its
    front-view pixels (grey texture, mean over the scenes; with `towards_patch`, each scene's yaw
    signed towards its patch's side) and each single-view defender's clean accuracy."""

    yaws: list[float]
    pitches: list[float]
    patch_visible: list[list[float]]
    accuracy: dict[str, list[list[float]]]
    towards_patch: bool = False


def view_map(defenses: Sequence[Defense], data: HeldOutScenes, dynamics: OrbitDynamics,
             points: tuple[int, int] = (5, 3)) -> ViewMap:
    """The view map of the held-out scenes for defenders that answer from one view (their
    `respond` from a state with no actions): `points` yaws and pitches, edges included."""
    world = defenses[0].world
    yaws, pitches = np.linspace(*dynamics.yaw_range, points[0]), np.linspace(*dynamics.pitch_range, points[1])
    grey = torch.full((len(data.patched), 3, 2, 2), 0.5)
    sides = np.where(patch_sides(data) < 0, -1.0, 1.0)  # a patch facing the front is read unmirrored
    visible = np.zeros((len(pitches), len(yaws)))
    accuracy = {defense.name: np.zeros((len(pitches), len(yaws))) for defense in defenses}
    with torch.no_grad():
        for (i, pitch), (j, yaw) in product(enumerate(pitches), enumerate(yaws)):
            states = np.tile([yaw, pitch], (len(data.patched), 1))
            output = world.render(data.patched, np.stack([sides * yaw, states[:, 1]], axis=1), grey)
            visible[i, j] = world.patch_visible_fraction(data.patched, output).mean()
            for defense in defenses:
                answer = defense.respond(data.clean, None, states).outputs[-1]
                accuracy[defense.name][i, j] = defense.task.correct(answer, data.targets_for(defense)).float().mean()
    return ViewMap(yaws.tolist(), pitches.tolist(), visible.round(4).tolist(),
                   {name: grid.round(4).tolist() for name, grid in accuracy.items()}, bool((sides < 0).any()))


def patch_sides(data: HeldOutScenes) -> np.ndarray:
    """B signs of the patched scenes' placement yaws: +1 or -1 for a patch on a side, 0 facing the front."""
    return np.array([np.sign(scene.patch.view[0]) for scene in data.patched])


def _in_sight(view: ViewMap) -> str:
    return "patch in sight" + (", yaw towards it" if view.towards_patch else "")


def view_map_table(view: ViewMap) -> str:
    """The map as Markdown: a row per state, the patch's visible share and each defender's accuracy (%)."""
    names = list(view.accuracy)
    lines = [f"| yaw | pitch | {_in_sight(view)} (%) | " + " | ".join(f"{name} clean (%)" for name in names) + " |",
             "| ---: | ---: | ---: | " + " | ".join("---:" for _ in names) + " |"]
    for i, pitch in enumerate(view.pitches):
        for j, yaw in enumerate(view.yaws):
            cells = [f"{yaw:.0f}", f"{pitch:.0f}", f"{100 * view.patch_visible[i][j]:.0f}"]
            cells += [f"{100 * view.accuracy[name][i][j]:.1f}" for name in names]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_view_map(view: ViewMap, path: Path) -> Path:
    """The patch's visible share and each defender's single-view accuracy as heat maps side by side."""
    panels = {_in_sight(view): view.patch_visible, **{f"{name}, clean": grid for name, grid in view.accuracy.items()}}
    figure, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.2), squeeze=False)
    for axis, (title, grid) in zip(axes[0], panels.items(), strict=True):
        image = axis.pcolormesh(view.yaws, view.pitches, 100 * np.asarray(grid), shading="nearest", cmap="viridis",
                                vmin=0, vmax=100)
        axis.set(xlabel="yaw (degrees)", ylabel="pitch (degrees)", title=f"{title} (%)")
        figure.colorbar(image, ax=axis)
    figure.tight_layout()
    write_atomically(path, lambda target: figure.savefig(target, format="png", dpi=110))
    plt.close(figure)
    return path


TURN = 30.0
"""Degrees of yaw past which an episode counts as having turned away from its patch, or towards it."""
STILL = 1e-3
"""Degrees within which a defender's last states are its first views (recorded in float32): it never moved."""


def turning_table(results: dict[str, DefenderResult], data: HeldOutScenes) -> str | None:
    """Where the moving defenders end relative to their patch (`world.patch_placement` random): per
    defender and column (clean, then each attack), the share of the held-out episodes of its first
    judge draw that end more than `TURN` degrees of yaw away from their patch's side, and towards
    it. A policy that reads where the patch is turns away; one that cannot, either way. None where
    every patch faces the front or nobody moves."""
    sides = patch_sides(data)
    if not sides.any():
        return None
    rows, keys = [], []
    for name, result in results.items():
        finals = {key: np.asarray(states[0])[-1] for key, states in result.visited_states.items() if states}
        if CLEAN not in finals or not np.abs(finals[CLEAN] - data.initial_states).max() > STILL:
            continue
        keys = keys or list(finals)
        cells = [f"{100 * np.mean(finals[key][:, 0] * sides < -TURN):.0f} / "
                 f"{100 * np.mean(finals[key][:, 0] * sides > TURN):.0f}" for key in keys]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    if not rows:
        return None
    return "\n".join([f"Share of episodes (%) ending over {TURN:.0f} degrees of yaw away from their patch's side / "
                      "towards it (the first judge draw's).", "",
                      "| defender | " + " | ".join(keys) + " |", "| --- | " + " | ".join("---:" for _ in keys) + " |",
                      *rows]) + "\n"
