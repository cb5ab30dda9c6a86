"""Tasks: what the prediction y is, what the loss L is, and what counts as correct."""

from reinead.errors import ConfigError
from reinead.tasks.base import Task
from reinead.tasks.classification import Classification
from reinead.tasks.detection import Detection
from reinead.tasks.verification import Identities, Verification

TASKS = ("classification", "verification", "detection")


def create_task(name: str, world) -> Task:
    """The task a run's backbone is pre-trained on; `Task.bind` gives the task the defenders use."""
    if name == "classification":
        return Classification(len(world.class_names))
    if name == "verification":
        return Identities(world.num_scenes("train"))
    if name == "detection":
        return Detection()
    raise ConfigError(f"unknown task {name!r}; choose from {', '.join(TASKS)}")


__all__ = ["TASKS", "Classification", "Detection", "Identities", "Task", "Verification", "create_task"]
