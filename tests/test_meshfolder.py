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


def robotics_lamp() -> trimesh.Trimesh:
    """A mesh in the robotics convention: tall along +Z (Z-up), its front, red, facing +X."""
    lamp = trimesh.creation.box(extents=(0.4, 0.4, 1.6))
    lamp.unmerge_vertices()  # every corner of one face only, so the face colours stay sharp
    front = lamp.face_normals[:, 0] > 0.9
    colors = np.where(front[:, None], [220, 20, 20, 255], [120, 120, 120, 255]).astype(np.uint8)
    corners = np.zeros((len(lamp.vertices), 4), np.uint8)
    corners[lamp.faces] = colors[:, None]  # each corner takes its one face's colour
    lamp.visual = trimesh.visual.ColorVisuals(lamp, vertex_colors=corners)
    return lamp


def front_view(world: World) -> tuple[float, float]:
    """The object's height over its width in the front view, and how much redder than green it is there."""
    out = world.render([world.scene("train", 0, patched=False)], np.zeros((1, 2)))
    mask = out.object_mask[0, 0] > 0.5
    height, width = int(mask.any(1).sum()), int(mask.any(0).sum())
    image = out.image[0]
    return height / width, float(image[0][mask].mean() - image[1][mask].mean())


def test_a_z_up_mesh_stands_upright_with_its_front_to_the_front_view(tmp_path):
    """Read as it comes, a Z-up lamp lies along the line of sight (seen end-on, grey); with its
    axes given, in the world config or in the folder's reinead.yaml, it stands upright (three
    times taller than wide) with its red front to the front view."""
    (tmp_path / "lamp").mkdir()
    robotics_lamp().export(tmp_path / "lamp" / "lamp.ply")
    as_it_comes = front_view(World(WorldConfig(source=str(tmp_path))))
    given = front_view(World(WorldConfig(source=str(tmp_path), up_axis="+z", front_axis="+x")))
    (tmp_path / "reinead.yaml").write_text("up_axis: +z\nfront_axis: +x\n")
    from_file = front_view(World(WorldConfig(source=str(tmp_path))))
    assert as_it_comes[0] == pytest.approx(1.0, abs=0.15) and as_it_comes[1] < 0.05
    for shape, red in (given, from_file):
        assert shape > 3.0 and red > 0.3
    turned = front_view(World(WorldConfig(source=str(tmp_path), front_axis="-x")))  # the file's up, its back
    assert turned[0] > 3.0 and turned[1] < 0.05
    from reinead.cli import main

    sheet = tmp_path / "sheet.png"
    assert main(["render", "--source", str(tmp_path), "--split", "train", "--up-axis", "+z", "--front-axis", "+x",
                 "--out", str(sheet)]) == 0 and sheet.is_file()


def test_an_up_along_z_alone_takes_the_front_x(tmp_path, capsys):
    """An up of +z or -z given without a front would be parallel to the default front -z: the
    files are read with the Z-up sets' front +x instead, as `render --help` says."""
    from reinead.cli import build_parser, main
    from reinead.world.meshfolder import folder_orientation

    (tmp_path / "lamp").mkdir()
    robotics_lamp().export(tmp_path / "lamp" / "lamp.ply")
    assert folder_orientation(tmp_path, "+z", None).front == "+x"
    assert folder_orientation(tmp_path, "-z", None).front == "+x"
    assert folder_orientation(tmp_path, "+x", None).front == "-z"
    alone = front_view(World(WorldConfig(source=str(tmp_path), up_axis="+z")))
    given = front_view(World(WorldConfig(source=str(tmp_path), up_axis="+z", front_axis="+x")))
    assert alone == pytest.approx(given)
    (tmp_path / "reinead.yaml").write_text("up_axis: +z\n")
    assert folder_orientation(tmp_path, None, None).front == "+x"
    sheet = tmp_path / "sheet.png"
    assert main(["render", "--source", str(tmp_path), "--split", "train", "--up-axis", "+z",
                 "--out", str(sheet)]) == 0 and sheet.is_file()
    render = build_parser()._subparsers._group_actions[0].choices["render"]
    assert "or +x when the up axis is +z or -z" in " ".join(render.format_help().split())


@pytest.mark.parametrize(("settings", "metadata", "message"), [
    ({"up_axis": "+z", "front_axis": "-z"}, None, "up_axis \\+z and front_axis -z must be perpendicular"),
    ({"up_axis": "up"}, None, "up_axis must be one of \\+x, -x, \\+y, -y, \\+z, -z, got 'up'"),
    ({}, "upaxis: +z\n", "reinead.yaml has no field upaxis"),
    ({}, "up_axis: +z\nfront_axis: -z\n", "up_axis \\+z and front_axis -z must be perpendicular"),
])
def test_bad_axes_are_refused_by_name(tmp_path, settings, metadata, message):
    from reinead.errors import ConfigError

    (tmp_path / "lamp").mkdir()
    robotics_lamp().export(tmp_path / "lamp" / "lamp.ply")
    if metadata is not None:
        (tmp_path / "reinead.yaml").write_text(metadata)
    with pytest.raises(ConfigError, match=message):
        World(WorldConfig(source=str(tmp_path), **settings))
    with pytest.raises(ConfigError, match="turn a mesh folder's files"):
        WorldConfig(up_axis="+z")
    with pytest.raises(ConfigError, match="classes pick embedded classes"):
        WorldConfig(source=str(tmp_path), classes=("mug",))


@pytest.mark.slow
def test_a_tiny_training_on_a_z_up_mesh_folder_completes_from_the_command_line(tmp_path):
    """Two classes of Z-up meshes as a robotics set ships them (lamps with a red front, balls),
    four of each, their axes in a reinead.yaml: `reinead train` trains every stage on them."""
    import json
    import subprocess
    import sys

    folder = tmp_path / "meshes"
    for index in range(4):
        (folder / "lamp").mkdir(parents=True, exist_ok=True)
        (folder / "ball").mkdir(exist_ok=True)
        lamp = robotics_lamp()
        lamp.apply_scale((1.0, 1.0, 1.0 + 0.1 * index))
        lamp.export(folder / "lamp" / f"lamp_{index}.ply")
        coloured_sphere((20, 20, 120 + 30 * index)).export(folder / "ball" / f"ball_{index}.ply")
    (folder / "reinead.yaml").write_text("up_axis: +z\nfront_axis: +x\n")
    settings = [f"world.source={folder}", "world.classes=null", "world.image_size=32", "online.iterations=2"]
    command = [sys.executable, "-m", "reinead", "train", "--preset", "tiny", "--out", str(tmp_path / "run"),
               *(arg for setting in settings for arg in ("--set", setting))]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "run" / "checkpoints" / "defender_online.pt").is_file()
    phases = {json.loads(line)["phase"] for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()}
    assert phases == {"backbone", "offline", "online"}


def test_the_render_benchmark_renders_a_mesh_folder(mesh_folder):
    """`reinead bench render --source FOLDER`: the folder's scenes, timed, and said in the report."""
    from reinead.bench.render import bench_render

    figures = bench_render(batch=4, image_size=16, runs=1, source=str(mesh_folder))
    assert figures.source == str(mesh_folder) and figures.seconds_per_batch > 0
    assert f"world {mesh_folder}" in figures.report()[0]
