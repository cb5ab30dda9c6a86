"""Loading a folder of textured meshes (the OmniObject3D layout), with meshes the tests write."""

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from reinead.errors import AssetError
from reinead.world.meshfolder import MeshFolderLibrary, load_mesh
from reinead.world.world import World, WorldConfig


def textured_box(color: tuple[int, int, int]) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    box.apply_translation((5.0, 1.0, 0.0))  # off-centre and not unit sized
    uv = (box.vertices[:, :2] - box.vertices[:, :2].min(0)) / np.ptp(box.vertices[:, :2], axis=0)
    image = Image.new("RGB", (8, 8), color)
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return box


def coloured_sphere(color: tuple[int, int, int]) -> trimesh.Trimesh:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    sphere.visual = trimesh.visual.ColorVisuals(sphere, vertex_colors=np.tile([*color, 255], (len(sphere.vertices), 1)))
    return sphere


@pytest.fixture
def mesh_folder(tmp_path):
    """crate: two OBJ with UV textures (OmniObject3D nesting) and a GLB; ball: two PLY with vertex colours."""
    for i in range(2):
        scan = tmp_path / "crate" / f"crate_{i:03d}" / "Scan"
        scan.mkdir(parents=True)
        textured_box((200, 30, 30)).export(scan / "Scan.obj")
    textured_box((30, 200, 30)).export(tmp_path / "crate" / "crate_glb.glb")
    (tmp_path / "ball").mkdir()
    for i in range(2):
        coloured_sphere((20, 20, 220)).export(tmp_path / "ball" / f"ball_{i}.ply")
    (tmp_path / "notes").mkdir()  # a folder without meshes is not a class
    (tmp_path / "notes" / "readme.txt").write_text("no meshes here")
    return tmp_path


def test_classes_and_split_by_instance(mesh_folder):
    library = MeshFolderLibrary(mesh_folder, test_fraction=0.3)
    assert library.class_names == ("ball", "crate")
    assert library.count("train") + library.count("test") == 5
    assert sorted(library.labels("test").tolist()) == [0, 1]  # one of each class held out


@pytest.mark.parametrize("pattern", ["crate/*/Scan/Scan.obj", "crate/*.glb", "ball/*.ply"])
def test_each_format_loads_centred_in_a_unit_box(mesh_folder, pattern):
    path = sorted(mesh_folder.glob(pattern))[0]
    mesh = load_mesh(path, texture_size=16)
    low, high = mesh.vertices.min(0), mesh.vertices.max(0)
    assert (high - low).max() == pytest.approx(1.0, abs=1e-5)
    assert np.allclose((low + high) / 2, 0, atol=1e-5)
    assert mesh.texture.shape == (16, 16, 3)


def test_texture_and_vertex_colours_reach_the_image(mesh_folder):
    world = World(WorldConfig(source=str(mesh_folder), test_fraction=0.3, texture_size=16))
    colours = {}
    for index in range(world.num_scenes("train")):
        scene = world.scene("train", index, patched=False)
        with torch.no_grad():
            out = world.render([scene], np.zeros((1, 2)))
        seen = out.object_mask[0, 0] > 0
        colours[scene.asset.name] = out.image[0][:, seen].mean(1)
    for name, colour in colours.items():
        dominant = int(colour.argmax())
        if name.endswith(".obj"):
            assert dominant == 0
        elif name.endswith(".glb"):
            assert dominant == 1
        else:
            assert dominant == 2, name


def test_patch_on_a_loaded_mesh(mesh_folder):
    world = World(WorldConfig(source=str(mesh_folder), test_fraction=0.3, texture_size=16))
    scene = world.scene("train", 0)
    out = world.render([scene], np.zeros((1, 2)), torch.rand(3, 32, 32))
    assert out.patch_mask.sum() > 50


def test_missing_and_empty_folders_are_refused(tmp_path):
    with pytest.raises(AssetError, match="does not exist"):
        MeshFolderLibrary(tmp_path / "nowhere")
    (tmp_path / "empty_class").mkdir()
    with pytest.raises(AssetError, match="no class subfolder with meshes"):
        MeshFolderLibrary(tmp_path)


def test_mesh_without_faces_is_refused(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(AssetError, match="no faces"):
        load_mesh(path)
