"""What each task's evaluation runs and writes, in one place for the demo and the benchmark: the
grid (ASR for classification; both modes of table 1 for verification; AP, tables 5 and 6, for
detection), the report and the picture of one episode."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from reinead.defenses.base import Defense
from reinead.eval.detection import boxes_episode, detection_table, evaluate_detection, write_detection_report
from reinead.eval.evaluate import evaluate
from reinead.eval.report import episode_picture, markdown_table, noise_episode, write_report
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.verification import evaluate_verification, verification_sections
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


def evaluate_task(task: str, world: World, defenses: Sequence[Defense], attacks: dict[str, dict],
                  data: HeldOutScenes, seed: int = 0, log: Callable[[str], None] = print, seeds: int = 1,
                  folder: Path | None = None) -> tuple[dict, dict, dict[str, str]]:
    """The task's grid: its results by defender, what it adds to the report's JSON (verification's
    calibration) and its report sections (the two halves of table 1)."""
    grid = (world, defenses, attacks, data, seed, log, seeds, folder)
    if task == "verification":
        results, calibration = evaluate_verification(*grid)
        return results, {"verification": calibration}, verification_sections(results)
    if task == "detection":
        return evaluate_detection(*grid), {}, {}
    return evaluate(*grid), {}, {}


def task_table(task: str, results: dict, sections: dict[str, str]) -> str:
    """The task's table of a grid's results: ASR, AP (tables 5 and 6) or, for verification, the
    two halves of table 1 (`sections`, as `evaluate_task` returned them) one after the other."""
    if task == "detection":
        return detection_table(results)
    if task == "verification":
        return "\n".join(f"{title}\n\n{body}" for title, body in sections.items())
    return markdown_table(results)


def write_task_report(task: str, folder: Path, results: dict, meta: dict, sections: dict[str, str],
                      per_step: list[str] | None = None, figure_attack: str = "eot",
                      dynamics: OrbitDynamics | None = None) -> str:
    """results.json and results.md in the task's layout (and, but for detection, the accuracy per
    step under `figure_attack`, impersonation's for verification, and, given the dynamics, the
    states the movers visited); returns the main table."""
    if task == "detection":
        return write_detection_report(folder, results, meta, sections)
    per_step_attack = f"impersonation_{figure_attack}" if task == "verification" else figure_attack
    region = None if dynamics is None else (dynamics.yaw_range, dynamics.pitch_range)
    return write_report(folder, results, meta, sections, per_step, per_step_attack, region)


def episode_figure(defense: Defense, data: HeldOutScenes, seed: int, path: Path) -> Path:
    """The picture of the defender's episode on the first held-out scene wearing a noise patch:
    what it saw and said (its class; for verification its similarity to its own embedding of the
    clean scene; for detection its boxes)."""
    task = defense.task.name
    if task == "detection":
        return boxes_episode(defense, data, seed, path)
    response, views = noise_episode(defense, data, seed)
    states = response.states[:, 0].numpy()
    if task == "verification":
        with torch.no_grad():
            clean = defense.predict(data.clean[:1], None, data.initial_states[:1])[-1]
        similarity = [float(torch.cosine_similarity(step, clean).item()) for step in response.outputs]
        return episode_picture(views, states, [f"cos {s:.2f}" for s in similarity], "", path)
    names = defense.world.class_names
    predictions = [names[int(step[0].argmax())] for step in response.outputs]
    return episode_picture(views, states, predictions, names[data.patched[0].label], path)
