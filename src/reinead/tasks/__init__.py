"""Tasks: what the prediction y is, what the loss L is, and what counts as correct."""

from reinead.tasks.base import Task
from reinead.tasks.classification import Classification

__all__ = ["Classification", "Task"]
