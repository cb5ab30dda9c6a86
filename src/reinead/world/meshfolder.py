"""A folder of textured meshes as a world: real scans (OmniObject3D) plug in unchanged.

Layout: one subfolder per class; every mesh file below it (OBJ, GLB, GLTF, PLY, at any depth,
so OmniObject3D's `<class>/<instance>/Scan/Scan.obj` works as it is) is one instance.
Instances are split into train and test per class by a seeded shuffle. A mesh keeps its UV
texture (resized to the world's texture size) or its vertex colours (over a white texture
mapped by box projection, which an attack on the texture can still paint); it is turned so
that its up and front axes are the world's (`Orientation`), then centred and scaled to a unit box
(appendix D.1) when it is read.

Sets differ in their axes: glTF and most scan sets (OmniObject3D) are Y-up, robotics and CAD
sets Z-up with the front along +X, and ShapeNet-style sets Y-up with the front along +Z. The
axes are the world config's (`world.up_axis`, `world.front_axis`) or, when the config leaves
them unset, those of a `reinead.yaml` beside the class folders (`up_axis: +z`, `front_axis: +x`),
else Y-up and front -Z, the world's own: the front view looks at the object's -Z side. An up
given without a front that lies along Z (so parallel to the default front) takes the front +X
of the Z-up sets instead (`default_front`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from reinead.config import load_yaml
from reinead.errors import AssetError, ConfigError
from reinead.world.cache import CAPACITY
from reinead.world.decimate import decimated
from reinead.world.library import AssetLibrary, check_split
from reinead.world.mesh import TexturedMesh, box_projection_uvs, normalized
from reinead.world.scene import ObjectAsset

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply")
AXES = {f"{sign}{name}": sign_value * np.eye(3)[index] for index, name in enumerate("xyz")
        for sign, sign_value in (("+", 1.0), ("-", -1.0))}
"""The axes a mesh file's up and front may lie along, by name."""
METADATA = "reinead.yaml"
"""The file beside a mesh folder's classes that may give its axes (`up_axis`, `front_axis`)."""


def check_axis(name: str, axis: str) -> None:
    """Refuse an axis name that is not one of `AXES`."""
    if axis not in AXES:
        raise ConfigError(f"{name} must be one of {', '.join(AXES)}, got {axis!r}")


@dataclass(frozen=True)
class Orientation:
    """Which axes of a mesh file are up and front (the side the front view sees); reading a mesh
    turns them to the world's, +Y up and front -Z."""

    up: str = "+y"
    front: str = "-z"

    def __post_init__(self) -> None:
        for name, axis in (("up_axis", self.up), ("front_axis", self.front)):
            check_axis(name, axis)
        if self.up[1] == self.front[1]:
            raise ConfigError(f"up_axis {self.up} and front_axis {self.front} must be perpendicular")

    def rotation(self) -> np.ndarray:
        """The 3 x 3 rotation R with R up = +Y and R front = -Z (rows: right, up, back)."""
        up, back = AXES[self.up], -AXES[self.front]
        return np.stack([np.cross(up, back), up, back])


def default_front(up: str) -> str:
    """The front of files whose up alone is given: the world's -Z, or +X (the robotics and CAD
    sets' front) when the up lies along Z, parallel to -Z."""
    return "+x" if up[1:] == "z" else "-z"


def folder_orientation(root: Path, up: str | None, front: str | None) -> Orientation:
    """The axes of the mesh folder `root`: those given, else its `reinead.yaml`'s, else the world's
    (the front `default_front` of the up)."""
    saved = load_yaml(root / METADATA) if (root / METADATA).is_file() else {}
    unknown = sorted(set(saved) - {"up_axis", "front_axis"})
    if unknown:
        raise ConfigError(f"{root / METADATA} has no field {', '.join(unknown)}; it has up_axis, front_axis")
    up = str(up or saved.get("up_axis", "+y"))
    return Orientation(up, str(front or saved.get("front_axis") or default_front(up)))


def find_meshes(root: Path) -> dict[str, list[Path]]:
    """Mesh files per class subfolder, both sorted; classes without meshes are skipped."""
    if not root.exists():
        raise AssetError(f"mesh folder {root} does not exist")
    if not root.is_dir():
        raise AssetError(f"mesh folder {root} is not a folder")
    classes = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
        if files:
            classes[folder.name] = files
    if not classes:
        raise AssetError(f"mesh folder {root} holds no class subfolder with meshes "
                         f"({', '.join(MESH_SUFFIXES)})")
    return classes


def _image_of(visual: trimesh.visual.TextureVisuals) -> Image.Image | None:
    material = visual.material
    for attribute in ("image", "baseColorTexture"):
        image = getattr(material, attribute, None)
        if image is not None:
            return image
    return None


def _texture_array(image: Image.Image, size: int) -> np.ndarray:
    rgb = image.convert("RGB").resize((size, size), Image.Resampling.BILINEAR)
    return np.asarray(rgb, dtype=np.float32) / 255.0


def to_textured_mesh(mesh: trimesh.Trimesh, texture_size: int) -> TexturedMesh:
    """Our mesh from a trimesh one: UV texture, vertex colours, or a plain grey surface."""
    vertices = np.asarray(mesh.vertices, dtype=np.float32)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise AssetError("the mesh has no faces")
    visual = mesh.visual
    white = np.ones((texture_size, texture_size, 3), np.float32)
    if visual.kind == "texture" and visual.uv is not None and _image_of(visual) is not None:
        uv = np.asarray(visual.uv, dtype=np.float32)
        corner = uv[faces]
        corner = np.stack([corner[..., 0], 1.0 - corner[..., 1]], axis=-1)  # v up -> v down
        texture = _texture_array(_image_of(visual), texture_size)
        return normalized(TexturedMesh(vertices, faces, corner, texture))
    uvs = box_projection_uvs(vertices, faces)
    if visual.kind in ("vertex", "face"):
        colors = np.asarray(visual.vertex_colors[:, :3], dtype=np.float32) / 255.0
        return normalized(TexturedMesh(vertices, faces, uvs, white, colors))
    return normalized(TexturedMesh(vertices, faces, uvs, white * 0.7))


def load_mesh(path: Path, texture_size: int = 128, orientation: Orientation = Orientation(),
              face_budget: int | None = None) -> TexturedMesh:
    """Read one mesh file (all its parts merged into one mesh), turned to the world's axes, with at
    most `face_budget` faces (`decimate.decimated`; None: all of them)."""
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as error:  # trimesh raises many kinds for unreadable files
        raise AssetError(f"cannot read mesh {path}: {error}") from error
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise AssetError(f"mesh {path} has no faces")
    rotation = np.eye(4)
    rotation[:3, :3] = orientation.rotation()
    loaded.apply_transform(rotation)
    try:
        mesh = to_textured_mesh(loaded, texture_size)
        return mesh if face_budget is None else decimated(mesh, face_budget)
    except AssetError as error:
        raise AssetError(f"mesh {path}: {error}") from error


class MeshFolderLibrary(AssetLibrary):
    """The meshes of a folder, split by instance within each class."""

    def __init__(self, root: str | Path, test_fraction: float = 0.2, seed: int = 0,
                 texture_size: int = 128, cache_capacity: int = CAPACITY, up_axis: str | None = None,
                 front_axis: str | None = None, face_budget: int | None = None) -> None:
        super().__init__(cache_capacity)
        if not 0.0 < test_fraction < 1.0:
            raise ConfigError(f"test fraction must lie in (0, 1), got {test_fraction}")
        meshes = find_meshes(Path(root))
        self.orientation = folder_orientation(Path(root), up_axis, front_axis)
        self.class_names = tuple(meshes)
        self._texture_size, self._face_budget = texture_size, face_budget
        self._splits: tuple[list[tuple[int, Path]], list[tuple[int, Path]]] = ([], [])
        rng = np.random.default_rng(seed)
        for label, files in enumerate(meshes.values()):
            order = rng.permutation(len(files))
            tests = math.ceil(test_fraction * len(files)) if len(files) > 1 else 0
            for rank, position in enumerate(order):
                self._splits[rank >= len(files) - tests].append((label, files[position]))

    def count(self, split: str) -> int:
        return len(self._splits[check_split(split)])

    def labels(self, split: str) -> np.ndarray:
        return np.array([label for label, _ in self._splits[check_split(split)]], dtype=np.int64)

    def _load(self, split: str, index: int) -> ObjectAsset:
        label, path = self._splits[check_split(split)][index]
        mesh = load_mesh(path, self._texture_size, self.orientation, self._face_budget)
        return ObjectAsset(self.class_names[label], label, str(path), mesh)
