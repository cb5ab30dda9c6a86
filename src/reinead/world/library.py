"""Asset libraries: where the objects of a world come from, split by instance into train and test.

Two libraries share one interface: the embedded procedural library (nothing downloaded) and
a folder of textured meshes (`meshfolder`). Scenes are numbered class by class within a
split, and every asset is built on first use and kept.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from reinead.errors import ConfigError
from reinead.world.cache import CAPACITY, BoundedCache
from reinead.world.objects import CLASSES, build_object
from reinead.world.scene import ObjectAsset
from reinead.world.shades import SHADES, shade_names

SPLITS = ("train", "test")


def check_split(split: str) -> int:
    """The index of a split name, or a clear error."""
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
    return SPLITS.index(split)


class AssetLibrary(ABC):
    """Objects by split and index; `class_names[asset.label]` names an asset's class."""

    class_names: tuple[str, ...]

    def __init__(self, cache_capacity: int = CAPACITY) -> None:
        self._assets: BoundedCache[ObjectAsset] = BoundedCache(cache_capacity)

    @abstractmethod
    def count(self, split: str) -> int:
        """How many assets the split holds."""

    @abstractmethod
    def labels(self, split: str) -> np.ndarray:
        """The class label of every index of the split, without building any asset."""

    @abstractmethod
    def _load(self, split: str, index: int) -> ObjectAsset:
        """Build or read the asset (called once per asset)."""

    def asset(self, split: str, index: int) -> ObjectAsset:
        """The index-th asset of the split (0 <= index < count(split)), built on first use."""
        count = self.count(split)
        if not 0 <= index < count:
            raise ConfigError(f"scene index {index} is out of range: the {split} split has {count}")
        return self._assets.get((split, index), lambda: self._load(split, index))


class ProceduralLibrary(AssetLibrary):
    """The embedded world: every class of `objects.CLASSES` (or a chosen subset).

    Instance i of class c in a split is built from the seed (seed, c, split, i), so the
    train and test instances differ and every instance is reproducible on its own. With
    `shades` above 1 the world is fine-grained: each class splits into that many classes
    by the hue of the object's body ("red-mug", "cyan-mug"), and shade k joins the seed.
    """

    def __init__(
        self,
        classes: tuple[str, ...] | None = None,
        train_instances: int = 40,
        test_instances: int = 10,
        seed: int = 0,
        texture_size: int = 128,
        shades: int = 1,
        cache_capacity: int = CAPACITY,
    ) -> None:
        names = tuple(CLASSES) if classes is None else tuple(classes)
        unknown = [name for name in names if name not in CLASSES]
        if unknown or not names:
            raise ConfigError(f"unknown class {', '.join(unknown) or '(none given)'}; "
                              f"choose from {', '.join(CLASSES)}")
        if train_instances < 1 or test_instances < 1:
            raise ConfigError("each split needs at least one instance per class")
        if shades not in SHADES:
            raise ConfigError(f"shades must be one of {', '.join(map(str, SHADES))}, not {shades}")
        super().__init__(cache_capacity)
        self._shapes = names
        self._shades = shades
        self.class_names = names if shades == 1 else tuple(
            f"{hue}-{name}" for name in names for hue in shade_names(shades))
        self._instances = (train_instances, test_instances)
        self._seed = seed
        self._texture_size = texture_size

    def count(self, split: str) -> int:
        return len(self.class_names) * self._instances[check_split(split)]

    def labels(self, split: str) -> np.ndarray:
        return np.repeat(np.arange(len(self.class_names)), self._instances[check_split(split)])

    def _load(self, split: str, index: int) -> ObjectAsset:
        label, instance = divmod(index, self._instances[check_split(split)])
        shape, shade = divmod(label, self._shades)
        entropy = [self._seed, list(CLASSES).index(self._shapes[shape]), check_split(split), instance]
        hue = None
        if self._shades > 1:
            entropy.append(shade)
            hue = shade / self._shades
        mesh = build_object(self._shapes[shape], np.random.SeedSequence(entropy), self._texture_size, hue)
        name = self.class_names[label]
        return ObjectAsset(name, label, f"{name}/{split}/{instance:03d}", mesh)
