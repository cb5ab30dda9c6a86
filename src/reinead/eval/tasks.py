"""What each task's evaluation runs and writes, one class a task, registered by the task's name, so
the demo and the benchmark call the same methods whatever the task: the grid (ASR for
classification; both modes of table 1 for verification; AP, tables 5 and 6, for detection), its
table, the report and the picture of one episode."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import torch

from reinead.defenses.base import Defense
from reinead.defenses.registry import DEMO_DEFENSES
from reinead.errors import ConfigError
from reinead.eval.detection import boxes_episode, detection_table, evaluate_detection, write_detection_report
from reinead.eval.grid import evaluate
from reinead.eval.report import episode_picture, markdown_table, noise_episode, write_report
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.verification import evaluate_verification, verification_sections
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

RUN_ALONE = f"defenders={json.dumps(list(DEMO_DEFENSES))}"
"""The demo's defenders for a task other than classification: the run's own, without the sided
variant (`train.sided`), which was measured on classification alone."""


class TaskEvaluation:
    """A task's evaluation; this class is classification's (ASR and accuracy of every defender
    under every attack, the paper's classification tables), and the other tasks override what
    differs."""

    name: ClassVar[str] = "classification"
    sweeps: ClassVar[bool] = True
    """Whether the task draws the patch-size, shape and iteration sweeps and the loss landscape,
    which are classification's figures (where its config asks for them)."""
    attacks: ClassVar[tuple[str, ...] | None] = None
    """The attacks of the task's tables (None: the preset's); one the preset does not budget gets
    the preset's EoT budget (`budgets`)."""
    demo_overrides: ClassVar[tuple[str, ...]] = ()
    """What the task changes in the demo presets (`eval.evaluate_config.EvaluateConfig` settings)."""

    def budgets(self, attacks: dict[str, dict]) -> dict[str, dict]:
        """The task's attacks with the budgets of `attacks` (all of them when the task names none)."""
        if self.attacks is None:
            return attacks
        return {name: dict(attacks.get(name, attacks["eot"])) for name in self.attacks}

    def grid(self, world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
             seed: int = 0, log: Callable[[str], None] = print, seeds: int = 1,
             folder: Path | None = None) -> tuple[dict, dict, dict[str, str]]:
        """The results by defender, what the task adds to the report's JSON and its report sections."""
        return evaluate(world, defenses, attacks, data, seed, log, seeds, folder), {}, {}

    def table(self, results: dict, sections: dict[str, str]) -> str:
        """The table of a grid's results (`sections` as `grid` returned them)."""
        return markdown_table(results)

    def per_step_attack(self, figure_attack: str) -> str:
        """The column whose accuracy per step is drawn."""
        return figure_attack

    def write(self, folder: Path, results: dict, meta: dict, sections: dict[str, str],
              per_step: list[str] | None = None, figure_attack: str = "eot",
              dynamics: OrbitDynamics | None = None) -> str:
        """results.json and results.md, the accuracy per step under `figure_attack` and, given the
        dynamics, the states the movers visited; returns the main table."""
        region = None if dynamics is None else (dynamics.yaw_range, dynamics.pitch_range)
        return write_report(folder, results, meta, sections, per_step, self.per_step_attack(figure_attack), region)

    def episode(self, defense: Defense, data: HeldOutScenes, seed: int, path: Path) -> Path:
        """The defender's episode on the first held-out scene wearing a noise patch: what it saw
        and said at each step."""
        response, views = noise_episode(defense, data, seed)
        return episode_picture(views, response.states[:, 0].numpy(), self.said(defense, data, response.outputs),
                               self.truth(defense, data), path)

    def said(self, defense: Defense, data: HeldOutScenes, outputs: torch.Tensor) -> list[str]:
        names = defense.world.class_names
        return [names[int(step[0].argmax())] for step in outputs]

    def truth(self, defense: Defense, data: HeldOutScenes) -> str:
        return defense.world.class_names[data.patched[0].label]


class VerificationEvaluation(TaskEvaluation):
    """Impersonation and dodging, the two halves of table 1, on the face-recognition protocol."""

    name: ClassVar[str] = "verification"
    sweeps: ClassVar[bool] = False
    demo_overrides: ClassVar[tuple[str, ...]] = (RUN_ALONE, "further_geometries=[]", "test_limit=120")
    """The run's own defenders in one setting on 120 held-out identities, so that the demo keeps to
    its time."""

    def grid(self, world, defenses, attacks, data, seed=0, log=print, seeds=1, folder=None):
        results, calibration = evaluate_verification(world, defenses, attacks, data, seed, log, seeds, folder)
        return results, {"verification": calibration}, verification_sections(results)

    def table(self, results: dict, sections: dict[str, str]) -> str:
        return "\n".join(f"{title}\n\n{body}" for title, body in sections.items())

    def per_step_attack(self, figure_attack: str) -> str:
        return f"impersonation_{figure_attack}"

    def said(self, defense: Defense, data: HeldOutScenes, outputs: torch.Tensor) -> list[str]:
        """Each step's cosine similarity to the defender's own embedding of the clean scene."""
        with torch.no_grad():
            clean = defense.predict(data.clean[:1], None, data.initial_states[:1])[-1]
        return [f"cos {float(torch.cosine_similarity(step, clean).item()):.2f}" for step in outputs]

    def truth(self, defense: Defense, data: HeldOutScenes) -> str:
        return ""


class DetectionEvaluation(TaskEvaluation):
    """AP@[.50:.95] clean and under the hiding attacks (tables 5 and 6), with the boxes drawn."""

    name: ClassVar[str] = "detection"
    sweeps: ClassVar[bool] = False
    attacks: ClassVar[tuple[str, ...] | None] = ("eot", "uap", "sib", "advcat", "usp")
    """The hiding attacks of tables 5 and 6."""
    demo_overrides: ClassVar[tuple[str, ...]] = (RUN_ALONE, "further_geometries=[]", "test_limit=60")
    """The run's own defenders in one setting; the room makes every render about 4.5 times dearer,
    so the demo judges 60 held-out scenes (all 120 of the twelve-class world took 24 minutes on 2
    cores)."""

    def grid(self, world, defenses, attacks, data, seed=0, log=print, seeds=1, folder=None):
        return evaluate_detection(world, defenses, attacks, data, seed, log, seeds, folder), {}, {}

    def table(self, results: dict, sections: dict[str, str]) -> str:
        return detection_table(results)

    def write(self, folder, results, meta, sections, per_step=None, figure_attack="eot", dynamics=None) -> str:
        return write_detection_report(folder, results, meta, sections)

    def episode(self, defense: Defense, data: HeldOutScenes, seed: int, path: Path) -> Path:
        return boxes_episode(defense, data, seed, path)


TASK_EVALUATIONS: dict[str, TaskEvaluation] = {
    kind.name: kind() for kind in (TaskEvaluation, VerificationEvaluation, DetectionEvaluation)}
"""Each task's evaluation by the task's name (`tasks.TASKS`)."""


def task_evaluation(task: str) -> TaskEvaluation:
    if task not in TASK_EVALUATIONS:
        raise ConfigError(f"no evaluation for task {task!r}; choose from {', '.join(TASK_EVALUATIONS)}")
    return TASK_EVALUATIONS[task]
