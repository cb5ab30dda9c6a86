"""The world: a library of objects, the camera, the renderer and the patch settings, in one place.

This is the tensor-level API the trainer and the attacks use directly: scenes in, states in,
textures in, images out, with gradients through the textures. The Gymnasium environments
(`reinead.env`) are thin layers over it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from weakref import WeakKeyDictionary

import numpy as np
import torch

from reinead.errors import ConfigError, check_at_least
from reinead.world.cache import CAPACITY, BoundedCache
from reinead.world.camera import Camera
from reinead.world.decimate import FEWEST_FACES
from reinead.world.distractors import choose_distractors
from reinead.world.fragments import RenderOutput, RenderSettings
from reinead.world.library import AssetLibrary, ProceduralLibrary, check_split
from reinead.world.meshfolder import MeshFolderLibrary, Orientation, check_axis
from reinead.world.patch import FRONT, check_fraction, outline, place_patch, texture_mask
from reinead.world.placement import PlacementConfig, placement_views
from reinead.world.render import Renderer
from reinead.world.scene import Scene, absent_asset
from reinead.world.surroundings import Surroundings, build_surroundings, check_surroundings

EMBEDDED = "embedded"
SURROUNDINGS_STREAM = 0x5C3E  # keeps the surroundings' random numbers apart from the objects'


@dataclass(frozen=True)
class WorldConfig:
    """Where the objects come from and how they are seen.

    Attributes:
        source: "embedded" for the procedural library, or the path of a mesh folder.
        classes: the procedural classes to use (None: all of them).
        shades: split each procedural class into this many by the hue of its body (1, 2, 3,
            4 or 6): a fine-grained world, harder for the backbone and easier for a patch.
        train_instances: procedural instances per class in the train split.
        test_instances: procedural instances per class in the test split.
        test_fraction: share of each mesh-folder class held out for testing.
        up_axis, front_axis: which axes of a mesh folder's files are up and front (+x, -x, +y,
            -y, +z or -z; `world.meshfolder`); None: its `reinead.yaml`'s, else +y and -z.
        seed: seeds the procedural instances and the mesh-folder split.
        image_size: observation height and width in pixels.
        texture_size: side of every object texture, in texels.
        face_budget: the most faces a mesh-folder mesh keeps (None: all of them); a mesh with more
            is simplified by vertex clustering (`world.decimate`), as the paper simplifies its
            scans to 10k faces. The embedded objects have a few hundred each.
        patch_fraction: share of the object's bounding box in the patch's placement view (the
            front view, the paper's) that the patch covers, in (0, 0.6].
        patch_shape: rectangle, ellipse, diamond, pentagon, octagon or star.
        patch_texture_size: side of the patch texture, in texels.
        patch_placement: where each scene's patch sits (`world.placement`): at the centre of the
            front view (the paper's, the default) or placed from a view drawn per scene.
        render: shading, background and supersampling (anti-aliasing) of the renderer.
        ground: stand the object on a textured floor in a closed, textured room, so the
            background colour shows nowhere (the detection world; `surroundings`).
        distractors: how many objects of other classes of the same split stand around the
            object, beside and behind it, never hiding it from yaw in [-60, 60] and pitch in
            [0, 35]; 0 to 6. They count in the image but not in the object mask.
    """

    source: str = EMBEDDED
    classes: tuple[str, ...] | None = None
    shades: int = 1
    train_instances: int = 40
    test_instances: int = 10
    test_fraction: float = 0.2
    up_axis: str | None = None
    front_axis: str | None = None
    seed: int = 0
    image_size: int = 64
    texture_size: int = 128
    face_budget: int | None = None
    patch_fraction: float = 0.2
    patch_shape: str = "rectangle"
    patch_texture_size: int = 32
    patch_placement: PlacementConfig = field(default_factory=PlacementConfig)
    render: RenderSettings = field(default_factory=RenderSettings)
    ground: bool = False
    distractors: int = 0

    def __post_init__(self) -> None:
        check_surroundings(self.distractors, self.ground)
        if self.shades != 1 and self.source != EMBEDDED:
            raise ConfigError("shades split the embedded classes; a mesh folder's classes are its own")
        if self.classes is not None and self.source != EMBEDDED:
            raise ConfigError("classes pick embedded classes; a mesh folder's classes are its subfolders "
                              "(set world.classes=null)")
        if (self.up_axis or self.front_axis) and self.source == EMBEDDED:
            raise ConfigError("up_axis and front_axis turn a mesh folder's files; the embedded objects stand upright")
        if self.up_axis and self.front_axis:
            Orientation(self.up_axis, self.front_axis)  # refuses unknown or parallel axes
        for name, axis in (("up_axis", self.up_axis), ("front_axis", self.front_axis)):
            if axis is not None:
                check_axis(name, axis)
        check_fraction(self.patch_fraction)
        outline(self.patch_shape)  # refuses unknown shapes
        Camera(self.image_size)  # refuses small images
        if self.face_budget is not None:
            check_at_least(FEWEST_FACES, **{"world.face_budget": self.face_budget})


def open_library(config: WorldConfig, cache_capacity: int = CAPACITY) -> AssetLibrary:
    """The asset library the config names, keeping at most `cache_capacity` built assets."""
    if config.source == EMBEDDED:
        return ProceduralLibrary(config.classes, config.train_instances, config.test_instances,
                                 config.seed, config.texture_size, config.shades, cache_capacity)
    return MeshFolderLibrary(Path(config.source), config.test_fraction, config.seed, config.texture_size,
                             cache_capacity, config.up_axis, config.front_axis, config.face_budget)


def check_texture_values(textures: torch.Tensor, name: str) -> None:
    """Refuse textures that are not a float tensor of finite values in [0, 1]."""
    if not isinstance(textures, torch.Tensor) or not textures.is_floating_point():
        raise ConfigError(f"{name} must be a float tensor, got {type(textures).__name__}"
                          + (f" of {textures.dtype}" if isinstance(textures, torch.Tensor) else ""))
    # In numpy, whose reductions run on this thread: torch's would wake its OpenMP workers, which
    # then spin through the render's ray casting (docs/results.md, cost). NaN propagates
    # through min and max, and so does an infinity.
    values = textures.detach().cpu().float().numpy()  # float32 already: no copy (numpy has no bfloat16)
    low, high = float(values.min()), float(values.max())
    if not np.isfinite([low, high]).all():
        raise ConfigError(f"{name} hold NaN or infinite values")
    if low < 0 or high > 1:
        raise ConfigError(f"{name} must lie in [0, 1], got values in [{low:.3g}, {high:.3g}]")


class World:
    """Scenes of a library, rendered from camera states."""

    def __init__(self, config: WorldConfig | None = None, cache_capacity: int = CAPACITY) -> None:
        """`cache_capacity` bounds each cache of built assets, scenes and surroundings (`cache`):
        memory stays flat however many scenes a run walks through."""
        self.config = config or WorldConfig()
        self.cache_capacity = cache_capacity
        self.library = open_library(self.config, cache_capacity)
        if self.config.distractors and len(self.library.class_names) < 2:
            raise ConfigError("distractors need assets of another class than the target's: "
                              "the world has a single class")
        self.camera = Camera(self.config.image_size)
        self.renderer = Renderer(self.camera, self.config.render)
        self._scenes: BoundedCache[Scene] = BoundedCache(cache_capacity)
        self._surroundings: BoundedCache[Surroundings] = BoundedCache(cache_capacity)
        self._front_pixels: WeakKeyDictionary[Scene, float] = WeakKeyDictionary()

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.library.class_names

    def num_scenes(self, split: str) -> int:
        return self.library.count(split)

    def scene(self, split: str, index: int, patched: bool = True, shape: str | None = None,
              fraction: float | None = None, present: bool = True) -> Scene:
        """The index-th scene of a split, with a patch of the given (or default) shape and size,
        and its surroundings when the config asks for them (the same with or without patch).
        With `present` false the target is left out (`absent_asset`) and only its surroundings
        show: a detector's negative."""
        check_split(split)
        if not present:
            return self._scenes.get((split, index, "absent"), lambda: Scene(
                absent_asset(self.library.asset(split, index)), None, self.surroundings(split, index)))
        shape = self.config.patch_shape if shape is None else shape
        fraction = self.config.patch_fraction if fraction is None else check_fraction(fraction)
        key = (split, index, shape, fraction) if patched else (split, index)

        def build() -> Scene:
            asset, surroundings = self.library.asset(split, index), self.surroundings(split, index)
            if not patched:
                return Scene(asset, None, surroundings)
            for view in placement_views(self.config.patch_placement, self.config.seed, split, index):
                scene = Scene(asset, place_patch(asset.mesh, self.camera, fraction, shape, view), surroundings)
                if self._in_first_view(scene, view):
                    return scene
            return Scene(asset, place_patch(asset.mesh, self.camera, fraction, shape), surroundings)

        return self._scenes.get(key, build)

    def _in_first_view(self, scene: Scene, view: tuple[float, float]) -> bool:
        """Whether the scene's patch, placed from `view`, shows in the front view at least the share
        `PlacementConfig.min_front_share` of the pixels it covers in that view (the front count is
        kept for `front_patch_pixels`)."""
        covered = self.render([scene, scene], np.array([FRONT, view]), torch.full((3, 2, 2), 0.5)).patch_mask
        front, own = covered.sum(dim=(1, 2, 3)).tolist()
        self._front_pixels[scene] = front
        return front >= self.config.patch_placement.min_front_share * own > 0

    def _surroundings_seed(self, split: str, index: int) -> np.random.SeedSequence:
        return np.random.SeedSequence([SURROUNDINGS_STREAM, self.config.seed, check_split(split), index])

    def distractors(self, split: str, index: int) -> np.ndarray:
        """Indices in the split of the assets standing around the index-th scene (none of its class)."""
        count = self.config.distractors
        if not 0 <= index < self.num_scenes(split):
            raise ConfigError(f"scene index {index} is out of range: the {split} split has {self.num_scenes(split)}")
        choice = np.random.default_rng(self._surroundings_seed(split, index).spawn(2)[0])
        return choose_distractors(self.library.labels(split), index, count, choice)

    def surroundings(self, split: str, index: int) -> Surroundings | None:
        """The room and distractors of the index-th scene of a split (None when the config has
        neither), fixed by (seed, split, index) and built once."""
        if not self.config.ground and self.config.distractors == 0:
            return None
        def build() -> Surroundings:
            meshes = [self.library.asset(split, int(other)).mesh for other in self.distractors(split, index)]
            return build_surroundings(self.library.asset(split, index).mesh, meshes, self.camera,
                                      self._surroundings_seed(split, index).spawn(2)[1], self.config.ground)

        return self._surroundings.get((split, index), build)

    def patch_mask(self, shape: str | None = None) -> torch.Tensor:
        """1 x h x w float mask of the patch texture's texels that the shape shows."""
        size = self.config.patch_texture_size
        mask = texture_mask(self.config.patch_shape if shape is None else shape, size, size)
        return torch.from_numpy(mask).float()[None]

    def render(
        self,
        scenes: Sequence[Scene],
        states: np.ndarray | torch.Tensor,
        patch_textures: torch.Tensor | None = None,
        object_textures: torch.Tensor | None = None,
        camera_gradient: bool = False,
    ) -> RenderOutput:
        """Render B scenes from B states (yaw, pitch in degrees); see `Renderer.render`. Textures
        must be finite and in [0, 1] (refused otherwise: a render would not be an image), states
        finite; with `camera_gradient` the image is differentiable in the states too."""
        if len(scenes) == 0:
            raise ConfigError("nothing to render: give at least one scene")
        for name, textures in (("patch textures", patch_textures), ("object textures", object_textures)):
            if textures is not None:
                check_texture_values(textures, name)
        if not torch.isfinite(torch.as_tensor(states).detach().to(torch.float64)).all():
            raise ConfigError("camera states must be finite (yaw, pitch in degrees)")
        return self.renderer.render(scenes, states, patch_textures, object_textures, camera_gradient)

    def front_patch_pixels(self, scene: Scene) -> float:
        """How many pixels the scene's patch covers in the front view (cached per scene)."""
        if scene.patch is None:
            return 0.0
        if scene not in self._front_pixels:
            grey = torch.full((3, 2, 2), 0.5)
            output = self.render([scene], np.zeros((1, 2)), grey)
            self._front_pixels[scene] = float(output.patch_mask.sum())
        return self._front_pixels[scene]

    def patch_visible_fraction(self, scenes: Sequence[Scene], output: RenderOutput) -> np.ndarray:
        """B visible patch pixels over each patch's front-view pixel count (0 without a patch)."""
        visible = output.patch_mask.sum(dim=(1, 2, 3)).detach().numpy()
        front = np.array([self.front_patch_pixels(scene) for scene in scenes])
        return np.divide(visible, front, out=np.zeros_like(visible), where=front > 0)
