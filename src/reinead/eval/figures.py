"""The paper's figures for an evaluation (PNG, matplotlib): the loss landscape over the views of
one scene with the defenders' trajectories drawn on it, and ASR against a swept setting (patch
size, patch shape, attack iterations)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from reinead.eval.intervals import wilson_interval
from reinead.io import write_atomically
from reinead.models.backbone import Backbone
from reinead.tasks.base import Task
from reinead.world.dynamics import OrbitDynamics
from reinead.world.scene import Scene
from reinead.world.world import World


def loss_landscape(world: World, backbone: Backbone, task: Task, scene: Scene, patch: torch.Tensor, label: int,
                   dynamics: OrbitDynamics, shape: tuple[int, int] = (15, 7)) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """The backbone's loss on the patched scene over a yaw x pitch grid of the feasible region:
    yaws (Y), pitches (P) and losses (P x Y)."""
    yaws = np.linspace(*dynamics.yaw_range, shape[0])
    pitches = np.linspace(*dynamics.pitch_range, shape[1])
    states = np.stack(np.meshgrid(yaws, pitches), axis=-1).reshape(-1, 2)
    with torch.no_grad():
        images = world.render([scene] * len(states), states, patch.expand(len(states), -1, -1, -1)).image
        losses = task.loss(backbone(images), torch.full((len(states),), label))
    return yaws, pitches, losses.cpu().numpy().reshape(len(pitches), len(yaws))


def plot_landscape(yaws: np.ndarray, pitches: np.ndarray, losses: np.ndarray, trajectories: dict[str, np.ndarray],
                   title: str, path: Path) -> Path:
    """The landscape as a heat map, each trajectory (T x 2 states) as a line from its first view."""
    figure, axis = plt.subplots(figsize=(7, 3.8))
    image = axis.pcolormesh(yaws, pitches, losses, shading="nearest", cmap="magma")
    figure.colorbar(image, ax=axis, label="backbone loss")
    for (name, states), colour in zip(trajectories.items(), ("cyan", "lime", "white"), strict=False):
        axis.plot(states[:, 0], states[:, 1], marker="o", color=colour, label=name)
        axis.annotate("s0", states[0], color=colour, xytext=(3, 3), textcoords="offset points")
    axis.set(xlabel="yaw (degrees)", ylabel="pitch (degrees)", title=title)
    axis.legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    write_atomically(path, lambda target: figure.savefig(target, format="png", dpi=120))
    plt.close(figure)
    return path


def plot_asr_against(settings: Sequence, asr: dict[str, list[float]], xlabel: str, title: str, path: Path,
                     trials: dict[str, float] | None = None) -> Path:
    """ASR (%) of each defender against a swept setting; categorical settings (shapes) as bars; with
    each defender's number of clean-correct scenes (`trials`), the 95 % Wilson intervals as error bars."""
    figure, axis = plt.subplots(figsize=(7, 4))
    categorical = any(isinstance(value, str) for value in settings)
    positions = np.arange(len(settings))
    width = 0.8 / max(1, len(asr))
    colours = plt.get_cmap("tab20")(np.linspace(0, 1, max(2, len(asr))))  # distinct for up to 20 defenders
    for k, (name, values) in enumerate(asr.items()):
        percent = 100 * np.asarray(values)
        count = (trials or {}).get(name, 0.0)
        bounds = np.array([wilson_interval(v * count, count) for v in values]).T if count else None
        errors = None if bounds is None else np.abs(100 * bounds - percent)
        if categorical:
            axis.bar(positions + (k - (len(asr) - 1) / 2) * width, percent, width, yerr=errors, capsize=2, label=name,
                     color=colours[k])
        else:
            axis.errorbar(settings, percent, yerr=errors, marker="o", capsize=3, label=name, color=colours[k])
    if categorical:
        axis.set_xticks(positions, [str(value) for value in settings])
    axis.set(xlabel=xlabel, ylabel="ASR (%)", title=title, ylim=(0, 100))
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    write_atomically(path, lambda target: figure.savefig(target, format="png", dpi=120))
    plt.close(figure)
    return path
