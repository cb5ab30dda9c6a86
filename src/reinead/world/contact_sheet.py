"""A contact sheet of the world for a person to look at: classes by views, with and without patch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from PIL import Image, ImageDraw

from reinead.errors import ConfigError
from reinead.world.render import to_uint8
from reinead.world.world import World

LABEL_WIDTH = 72
HEADER_HEIGHT = 14


def sheet_states(yaw_range: tuple[float, float], pitch_range: tuple[float, float]) -> np.ndarray:
    """Five views of the feasible region: the front view, then its four corners."""
    (y0, y1), (p0, p1) = yaw_range, pitch_range
    front = (float(np.clip(0.0, y0, y1)), float(np.clip(0.0, p0, p1)))
    return np.array([front, (y0, p0), (y1, p0), (y0, p1), (y1, p1)])


def _to_pil(image: torch.Tensor) -> Image.Image:
    return Image.fromarray(to_uint8(image).numpy())


def contact_sheet(world: World, states: np.ndarray, split: str = "test", instance: int = 0,
                  seed: int = 0, classes: Sequence[int] | None = None) -> Image.Image:
    """One row per class (its `instance`-th object of the split, or its last), two columns
    per view: the clean object, then the same view with a random-noise patch."""
    if instance < 0:
        raise ConfigError(f"instance must be 0 or more (the instance-th object of each class), got {instance}")
    if world.num_scenes(split) == 0:
        raise ConfigError(f"the {split} split of the world holds no scene")
    all_labels = world.library.labels(split)
    labels = [label for label in range(len(world.class_names)) if (all_labels == label).any()]
    labels = labels if classes is None else list(classes)
    size = world.config.image_size
    texture = torch.rand(3, world.config.patch_texture_size, world.config.patch_texture_size,
                         generator=torch.Generator().manual_seed(seed))
    columns = 2 * len(states)
    sheet = Image.new("RGB", (LABEL_WIDTH + columns * size, HEADER_HEIGHT + len(labels) * size), "white")
    draw = ImageDraw.Draw(sheet)
    for view, (yaw, pitch) in enumerate(states):
        draw.text((LABEL_WIDTH + 2 * view * size + 2, 1), f"yaw {yaw:.0f} pitch {pitch:.0f}", fill="black")
    for row, label in enumerate(labels):
        members = np.flatnonzero(all_labels == label)
        index = int(members[min(instance, len(members) - 1)])
        clean = world.scene(split, index, patched=False)
        patched = world.scene(split, index)
        scenes = [clean] * len(states) + [patched] * len(states)
        with torch.no_grad():
            images = world.render(scenes, np.concatenate([states, states]), texture).image
        top = HEADER_HEIGHT + row * size
        draw.text((2, top + size // 2 - 5), clean.asset.class_name, fill="black")
        for view in range(len(states)):
            sheet.paste(_to_pil(images[view]), (LABEL_WIDTH + 2 * view * size, top))
            sheet.paste(_to_pil(images[len(states) + view]), (LABEL_WIDTH + (2 * view + 1) * size, top))
    return sheet
