"""A mesh folder of real textured objects built from 0 A.D.'s game art (Debian's `0ad-data`,
CC-BY-SA-3.0 by Wildfire Games): `reinead data 0ad --deb FILE --out DIR`.

The package's `public.zip` holds actors (`art/actors/**.xml`), each naming a mesh
(`<mesh>props/helmet/celt_agris.dae</mesh>`, stored as `art/meshes/props/helmet/celt_agris.dae.cached.pmd`)
and its texture variants (`<texture name="baseTex" file="props/helmet/celt_agris_iron.png"/>`, stored
as `art/textures/skins/props/helmet/celt_agris_iron.png.cached.dds`). An instance is one mesh with
the first of its base textures that the archive holds; a category is a kind of whole object picked by
the mesh's path (`CATEGORIES`), never a part such as a sail. Each instance is written as an OBJ with
its MTL and PNG texture, in one folder per category, with the folder's axes in its `reinead.yaml`
(the game's models are Y-up and face +Z); the world centres and scales them when it reads them.
"""

from __future__ import annotations

import hashlib
import io
import re
import shutil
import tempfile
import xml.etree.ElementTree as ElementTree
import zipfile
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from reinead.errors import AssetError
from reinead.progress import progress
from reinead.world.debian import extract_file
from reinead.world.meshfolder import METADATA
from reinead.world.pmd import read_pmd

PUBLIC_ZIP = "usr/share/games/0ad/mods/public/public.zip"
"""Where `0ad-data` installs the game's assets (one stored zip of 3.3 GB in version 0.0.26)."""
CATEGORIES: dict[str, str] = {
    "helmet": r"props/helmet/[^/]+",
    "shield": r"props/shield/[^/]+",
    "tree": r"gaia/[^/]*(tree|pine|palm|oak|cypress|cedar|fir|baobab|deciduous)[^/]*",
    "bush": r"gaia/[^/]*bush[^/]*",
    "rock": r"gaia/[^/]*(rock|stone)[^/]*",
    "tower": r"structural/[^/]*tower[^/]*",
    "wall": r"structural/[^/]*_wall[^/]*",
    "house": r"structural/[^/]*_house[^/]*",
    "temple": r"structural/[^/]*_temple[^/]*",
    "ship": r"structural/[^/]*ship[^/]*",
}
"""Each category's mesh paths (below `art/meshes/`, without `.dae`), tried in order: a wall's tower
is a tower. Each is a kind of whole object with at least 10 distinct meshes in version 0.0.26."""
PARTS = re.compile(r"(^|_)(props?|paintings?|roof|plants?|lantern|scaffold(ing)?|branch(es)?|needles|leaves|"
                   r"trunks?|base|decor|tiles?|shields|door|water|sails?|shrouds|tent|mast|flags?|ropes?|"
                   r"oars?|foundation|rubble|ruins?|back|front)(_|\d|$)")
"""Words of a mesh's name that make it a part of an object (a temple's roof, a ship's sail), not one."""
MIN_INSTANCES = 10
AXES = {"up_axis": "+y", "front_axis": "+z"}
LICENCE = """These meshes and textures are converted from 0 A.D.'s art (Debian package 0ad-data),
copyright Wildfire Games, licensed CC-BY-SA-3.0 (https://creativecommons.org/licenses/by-sa/3.0/).
They may be shared and adapted under the same licence, with this attribution.
"""


def mesh_file(mesh: str) -> str:
    """The archive path of an actor's `<mesh>`."""
    return f"art/meshes/{mesh}.cached.pmd"


def texture_file(texture: str) -> str:
    """The archive path of an actor's texture `file`."""
    return f"art/textures/skins/{texture}.cached.dds"


def actor_textures(archive: zipfile.ZipFile) -> dict[str, str]:
    """Each mesh the actors name, with the first (by name) of their base textures the archive holds."""
    names, textures = set(archive.namelist()), {}
    for actor in sorted(n for n in names if n.startswith("art/actors/") and n.endswith(".xml")):
        try:
            root = ElementTree.fromstring(archive.read(actor))
        except ElementTree.ParseError:
            continue  # a broken actor names nothing we can trust
        found = sorted(t.get("file", "") for t in root.iter("texture")
                       if t.get("name") == "baseTex" and texture_file(t.get("file", "")) in names)
        for mesh in (m.text.strip() for m in root.iter("mesh") if m.text):
            if found and mesh_file(mesh) in names:
                textures[mesh] = min(textures.get(mesh, found[0]), found[0])
    return textures


def category_of(mesh: str) -> str | None:
    """The first category whose pattern the mesh's path (without `.dae`) matches, or None for a mesh
    that matches none or whose name says it is a part (`PARTS`)."""
    stem = mesh.removesuffix(".dae")
    if PARTS.search(stem.rsplit("/", 1)[-1]):
        return None
    return next((name for name, pattern in CATEGORIES.items() if re.fullmatch(pattern, stem)), None)


def choose_instances(archive: zipfile.ZipFile, textures: dict[str, str], per_category: int,
                     seed: int = 0) -> dict[str, list[str]]:
    """Up to `per_category` meshes of each category, drawn by a seeded shuffle among its distinct
    meshes (a mesh whose bytes another has, a front and back of one shield, counts once)."""
    chosen: dict[str, list[str]] = {name: [] for name in CATEGORIES}
    seen: set[str] = set()
    for mesh in sorted(textures):
        category = category_of(mesh)
        digest = hashlib.sha256(archive.read(mesh_file(mesh))).hexdigest() if category else ""
        if category and digest not in seen:
            seen.add(digest)
            chosen[category].append(mesh)
    rng = np.random.default_rng(seed)
    return {name: sorted(rng.permutation(meshes)[:per_category].tolist()) for name, meshes in chosen.items()}


def to_trimesh(archive: zipfile.ZipFile, mesh: str, texture: str, texture_size: int) -> trimesh.Trimesh:
    """One instance as a textured trimesh, its texture in RGB (the renderer has no transparency)
    and at most `texture_size` texels a side (the game's textures run to 2,048; the world reads 128)."""
    try:
        model = read_pmd(archive.read(mesh_file(mesh)))
    except AssetError as error:
        raise AssetError(f"{mesh_file(mesh)}: {error}") from error
    image = Image.open(io.BytesIO(archive.read(texture_file(texture)))).convert("RGB")
    image.thumbnail((texture_size, texture_size), Image.Resampling.LANCZOS)
    uv = np.stack([model.uvs[:, 0], 1.0 - model.uvs[:, 1]], axis=1)  # OBJ's v points up
    visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return trimesh.Trimesh(model.positions, model.faces, vertex_normals=model.normals, visual=visual, process=False)


def write_obj(model: trimesh.Trimesh, folder: Path) -> None:
    """The model as `folder/mesh.obj` with its material and texture beside it."""
    folder.mkdir(parents=True)
    text, files = trimesh.exchange.obj.export_obj(model, include_texture=True, return_texture=True,
                                                  mtl_name="mesh.mtl")
    (folder / "mesh.obj").write_text(text)
    for name, data in files.items():
        (folder / name).write_bytes(data)


def build_mesh_set(deb: Path, out: Path, per_category: int = 30, texture_size: int = 256) -> dict[str, int]:
    """Write the mesh folder of `deb` (the `0ad-data` package) to `out` whole or not at all: built
    beside it (with the 3.3 GB `public.zip` streamed out of the package there for the while) and
    renamed at the end. Returns the instances per category."""
    if per_category < MIN_INSTANCES or texture_size < 1:
        raise AssetError(f"a category needs at least {MIN_INSTANCES} instances and a texture at least 1 texel "
                         f"a side; got {per_category} and {texture_size}")
    if out.exists():
        raise AssetError(f"{out} exists: choose a new folder for the mesh set")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}.") as work:
        public = extract_file(deb, PUBLIC_ZIP, Path(work) / "public.zip")
        built = Path(work) / "meshes"
        if not zipfile.is_zipfile(public):
            raise AssetError(f"{deb}'s {PUBLIC_ZIP} is not a zip archive")
        with zipfile.ZipFile(public) as archive:
            textures = actor_textures(archive)
            chosen = choose_instances(archive, textures, per_category)
            short = {name: len(meshes) for name, meshes in chosen.items() if len(meshes) < MIN_INSTANCES}
            if short:
                raise AssetError(f"{deb} has too few meshes for {short} (at least {MIN_INSTANCES} each)")
            jobs = [(name, mesh) for name, meshes in chosen.items() for mesh in meshes]
            for name, mesh in progress(jobs, "0 A.D. meshes"):
                stem = Path(mesh).name.removesuffix(".dae")
                write_obj(to_trimesh(archive, mesh, textures[mesh], texture_size), built / name / stem)
        (built / METADATA).write_text("".join(f"{key}: {value}\n" for key, value in AXES.items()))
        (built / "LICENCE.txt").write_text(LICENCE)
        shutil.move(str(built), str(out))
    return {name: len(meshes) for name, meshes in chosen.items()}
