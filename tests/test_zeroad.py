"""0 A.D.'s meshes: the PMD reader on files written here by hand, and `reinead data 0ad` on a small
archive of the same layout as Debian's `0ad-data` (no game data is downloaded or shipped)."""

import io
import struct
import tarfile
import zipfile

import numpy as np
import pytest

from reinead.errors import AssetError
from reinead.world.pmd import read_pmd

SQUARE = np.array([[-1, 0, 0], [1, 0, 0], [1, 2, 0], [-1, 2, 0]], np.float32)
"""A 2 x 2 square standing in the plane z = 0 (Y up), its UVs the corners of the texture."""
SQUARE_UVS = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def pmd_bytes(positions=SQUARE, uvs=SQUARE_UVS, faces=SQUARE_FACES, version=4, uv_sets=1) -> bytes:
    """A PMD file of a still mesh, written from its layout: no bones, no prop points; the second
    and later UV sets are junk a reader must skip."""
    vertices = b""
    for position, uv in zip(positions, uvs, strict=True):
        sets = [*uv] + [7.0, 7.0] * (uv_sets - 1)
        vertices += struct.pack(f"<6f{2 * uv_sets}f", *position, 0, 0, -1, *sets)
        vertices += struct.pack("<4B4f", 255, 255, 255, 255, 0, 0, 0, 0)
    counts = struct.pack("<II", len(positions), uv_sets) if version >= 4 else struct.pack("<I", len(positions))
    body = counts + vertices + struct.pack("<I", len(faces)) + np.asarray(faces, "<u2").tobytes()
    body += struct.pack("<I", 0) + (struct.pack("<I", 0) if version >= 2 else b"")
    return b"PSMD" + struct.pack("<II", version, len(body)) + body


@pytest.mark.parametrize(("version", "uv_sets"), [(4, 1), (4, 2), (3, 1), (1, 1)])
def test_a_pmd_file_reads_back_its_vertices_uvs_and_faces(version, uv_sets):
    mesh = read_pmd(pmd_bytes(version=version, uv_sets=uv_sets))
    assert np.array_equal(mesh.positions, SQUARE) and np.array_equal(mesh.uvs, SQUARE_UVS)
    assert np.array_equal(mesh.faces, SQUARE_FACES) and mesh.faces.dtype == np.int64
    assert np.array_equal(mesh.normals, np.tile([0, 0, -1], (4, 1)))


def test_a_pmd_reader_refuses_what_is_not_a_whole_pmd_file():
    good = pmd_bytes()
    with pytest.raises(AssetError, match="not a PMD file"):
        read_pmd(b"GLTF" + good[4:])
    with pytest.raises(AssetError, match="version 5"):
        read_pmd(good[:4] + struct.pack("<I", 5) + good[8:])
    with pytest.raises(AssetError, match="ends inside its faces"):
        read_pmd(good[:-14])
    with pytest.raises(AssetError, match="names vertex 9 of 4"):
        read_pmd(pmd_bytes(faces=[[0, 1, 9]]))


SAMPLES = {"helmet": "props/helmet/helmet_{}", "shield": "props/shield/shield_{}", "tree": "gaia/tree_oak_{}",
           "bush": "gaia/bush_{}", "rock": "gaia/rock_{}", "tower": "structural/rome_tower_{}",
           "wall": "structural/rome_wall_{}", "house": "structural/rome_house_{}",
           "temple": "structural/rome_temple_{}", "ship": "structural/rome_ship_{}"}
"""A mesh path of each category of `reinead.world.zeroad.CATEGORIES`."""


def actor(mesh: str, texture: str) -> bytes:
    return (f'<?xml version="1.0"?><actor version="1"><group><variant name="a"><mesh>{mesh}.dae</mesh>'
            f'<textures><texture file="{texture}.png" name="baseTex"/></textures></variant></group></actor>').encode()


def public_zip(per_category: int, extra: dict[str, bytes]) -> bytes:
    """A `public.zip` of `per_category` distinct red squares in each category, an actor for each,
    and the meshes of `extra` (path: PMD bytes) with actors of their own."""
    from PIL import Image

    texture = io.BytesIO()
    Image.new("RGB", (8, 8), (220, 20, 20)).save(texture, format="DDS")
    meshes = {pattern.format(i): pmd_bytes(positions=SQUARE * (1 + i + 100 * c))
              for c, pattern in enumerate(SAMPLES.values()) for i in range(per_category)} | extra
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("art/textures/skins/red.png.cached.dds", texture.getvalue())
        for number, (mesh, data) in enumerate(meshes.items()):
            archive.writestr(f"art/meshes/{mesh}.dae.cached.pmd", data)
            archive.writestr(f"art/actors/test/actor_{number}.xml", actor(mesh, "red"))
    return buffer.getvalue()


def ar_archive(members: dict[str, bytes]) -> bytes:
    """An ar archive as dpkg writes a .deb (deb(5)): 60-byte headers, members padded to even length."""
    out = b"!<arch>\n"
    for name, data in members.items():
        out += f"{name:<16}{0:<12}{0:<6}{0:<6}{100644:<8}{len(data):<10}`\n".encode() + data + b"\n" * (len(data) % 2)
    return out


def debian_package(path, public: bytes):
    data = io.BytesIO()
    with tarfile.open(fileobj=data, mode="w:xz") as tar:
        info = tarfile.TarInfo("./usr/share/games/0ad/mods/public/public.zip")
        info.size = len(public)
        tar.addfile(info, io.BytesIO(public))
    path.write_bytes(ar_archive({"debian-binary": b"2.0\n", "control.tar.xz": b"", "data.tar.xz": data.getvalue()}))
    return path


def test_reinead_data_0ad_builds_a_mesh_folder_the_world_reads(tmp_path, capsys):
    """Ten categories of ten meshes, with a copy of a helmet (counted once), a temple's roof (a part,
    left out) and a wall's tower (a tower): the folder holds each category's distinct whole objects,
    and the world renders them in their texture's red."""
    from reinead.cli import main
    from reinead.world.world import World, WorldConfig

    extra = {"props/helmet/helmet_copy": pmd_bytes(), "structural/rome_temple_roof": pmd_bytes(SQUARE * 30.5),
             "structural/rome_wall_tower": pmd_bytes(SQUARE * 40.5)}
    deb = debian_package(tmp_path / "0ad-data.deb", public_zip(10, extra))
    out = tmp_path / "meshes"
    assert main(["data", "0ad", "--deb", str(deb), "--out", str(out), "--per-category", "20"]) == 0
    assert "101 meshes in 10 categories" in capsys.readouterr().out
    counts = {folder.name: len(list(folder.glob("*/mesh.obj"))) for folder in out.iterdir() if folder.is_dir()}
    assert counts == {name: 11 if name == "tower" else 10 for name in SAMPLES}
    assert (out / "tower" / "rome_wall_tower").is_dir() and not (out / "temple" / "rome_temple_roof").exists()
    assert "CC-BY-SA-3.0" in (out / "LICENCE.txt").read_text()
    world = World(WorldConfig(source=str(out), image_size=32))
    scene = world.scene("train", 0, patched=False)
    image = world.render([scene], np.zeros((1, 2), np.float32)).image[0]
    red = (image[0] > 0.4) & (image[1] < 0.2) & (image[2] < 0.2)
    assert red.float().mean() > 0.1


def test_reinead_data_0ad_refuses_an_archive_it_cannot_use_and_writes_nothing(tmp_path, capsys):
    from reinead.cli import main

    few = debian_package(tmp_path / "few.deb", public_zip(9, {}))
    out = tmp_path / "meshes"
    assert main(["data", "0ad", "--deb", str(few), "--out", str(out)]) == 2
    assert "too few meshes" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [few]  # no folder, no leftover of the work
    (tmp_path / "plain.deb").write_bytes(ar_archive({"debian-binary": b"2.0\n", "data.tar.zst": b""}))
    assert main(["data", "0ad", "--deb", str(tmp_path / "plain.deb"), "--out", str(out)]) == 2
    assert "no data member readable here" in capsys.readouterr().err
    (tmp_path / "text.deb").write_text("hello")
    assert main(["data", "0ad", "--deb", str(tmp_path / "text.deb"), "--out", str(out)]) == 2
    assert "not a Debian package" in capsys.readouterr().err
    broken = bytearray((tmp_path / "plain.deb").read_bytes())
    broken[8 + 48:8 + 58] = b"ten bytes!"
    (tmp_path / "broken.deb").write_bytes(bytes(broken))
    assert main(["data", "0ad", "--deb", str(tmp_path / "broken.deb"), "--out", str(out)]) == 2
    assert "the ar header of 'debian-binary' has no size" in capsys.readouterr().err
    bad_mesh = debian_package(tmp_path / "bad.deb", public_zip(10, {"props/helmet/cut": pmd_bytes()[:30]}))
    assert main(["data", "0ad", "--deb", str(bad_mesh), "--out", str(out)]) == 2
    assert "art/meshes/props/helmet/cut.dae.cached.pmd: PMD data ends inside" in capsys.readouterr().err
    out.mkdir()
    assert main(["data", "0ad", "--deb", str(few), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
