"""The renderer: shapes, a golden image, a slow reference, and gradients through the textures."""

import numpy as np
import pytest
import torch

from reinead.errors import ConfigError
from reinead.world.camera import Camera
from reinead.world.fragments import RenderSettings
from reinead.world.mesh import TexturedMesh
from reinead.world.render import Renderer
from reinead.world.scene import ObjectAsset, Scene
from reinead.world.shade import sample_bilinear


def quad_scene(texture: np.ndarray) -> Scene:
    """A unit square in the z = 0 plane facing the front camera, u to the image's right."""
    # The front camera looks along +z with world +x on the image's left.
    vertices = np.array([[0.5, -0.5, 0], [-0.5, -0.5, 0], [-0.5, 0.5, 0], [0.5, 0.5, 0]], np.float32)
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # v down: top row of the texture at the top
    mesh = TexturedMesh(vertices, faces, uv[faces], texture.astype(np.float32))
    return Scene(ObjectAsset("quad", 0, "quad", mesh))


def test_output_shapes_and_ranges(small_world, noise_patch):
    scenes = [small_world.scene("train", i) for i in range(3)]
    out = small_world.render(scenes, np.array([[0, 0], [20, 10], [-30, 25]]), noise_patch)
    assert out.image.shape == (3, 3, 64, 64) and out.image.dtype == torch.float32
    assert out.image.min() >= 0 and out.image.max() <= 1
    for mask in (out.object_mask, out.patch_mask, out.depth):
        assert mask.shape == (3, 1, 64, 64)
    assert (out.patch_mask <= out.object_mask).all()
    assert (out.depth[out.object_mask > 0] > 0).all() and (out.depth[out.object_mask == 0] == 0).all()


def test_golden_quad_shows_its_texture_unmirrored():
    texture = np.zeros((2, 2, 3))
    texture[0, 0] = (1, 0, 0)  # top left red
    texture[0, 1] = (0, 1, 0)  # top right green
    texture[1, :] = (0, 0, 1)  # bottom blue
    camera = Camera(image_size=32, distance=0.8)  # the quad fills the view
    renderer = Renderer(camera, RenderSettings(ambient=1.0))
    image = renderer.render([quad_scene(texture)], np.zeros((1, 2))).image[0]
    assert image[:, 6, 6].tolist() == pytest.approx([1, 0, 0], abs=1e-4)
    assert image[:, 6, 25].tolist() == pytest.approx([0, 1, 0], abs=1e-4)
    assert image[:, 25, 16].tolist() == pytest.approx([0, 0, 1], abs=1e-4)


def test_lambert_shading_darkens_a_tilted_surface():
    white = np.ones((2, 2, 3))
    renderer = Renderer(Camera(image_size=32, distance=0.8), RenderSettings(ambient=0.0, light=(0, 0, -1)))
    scene = quad_scene(white)
    front = renderer.render([scene], np.zeros((1, 2))).image[0, :, 16, 16]
    tilted = renderer.render([scene], np.array([[60.0, 0.0]])).image[0, :, 16, 16]
    assert front.tolist() == pytest.approx([1, 1, 1], abs=1e-4)
    assert tilted.tolist() == pytest.approx([0.5] * 3, abs=0.02)  # cos 60


def first_hits(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Slow reference: Moller-Trumbore against every triangle, the nearest t per ray (inf on a miss)."""
    a, b, c = (triangles[:, k].astype(np.float64) for k in range(3))
    e1, e2 = b - a, c - a
    best = np.full(len(origins), np.inf)
    for i, (origin, direction) in enumerate(zip(origins.astype(np.float64), directions.astype(np.float64),
                                                strict=True)):
        p = np.cross(direction, e2)
        det = (e1 * p).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = origin - a
            u = (s * p).sum(1) / det
            q = np.cross(s, e1)
            v = (direction * q).sum(1) / det
            t = (e2 * q).sum(1) / det
        valid = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        if valid.any():
            best[i] = t[valid].min()
    return best


def test_hits_and_depth_match_a_slow_reference(small_world):
    scene = small_world.scene("train", 1, patched=False)
    state = (25.0, 15.0)
    origins, directions = small_world.camera.rays(np.array([state]))
    out = small_world.render([scene], np.array([state]))
    sample = np.random.default_rng(0).choice(64 * 64, 400, replace=False)
    reference = first_hits(scene.asset.mesh.triangles, origins[0, sample], directions[0, sample])
    mask = out.object_mask.flatten().numpy()[sample] > 0
    assert mask.any() and (~mask).any()
    assert mask.tolist() == np.isfinite(reference).tolist()
    assert np.allclose(out.depth.flatten().numpy()[sample][mask], reference[mask], atol=1e-4)


def test_the_direct_embree_binding_finds_embreex_hits_to_the_bit(small_world):
    """The ray caster calls Embree itself (ctypes and a compiled loop); embreex, which ships the
    same library, is the reference: same faces, barycentrics and distances for every ray, patch
    and object, from several views (a wrong RTCRayHit layout would read garbage here)."""
    from embreex import rtcore, rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from reinead.world.raycast import RayCaster

    for index, state in enumerate([(0.0, 0.0), (35.0, 20.0), (-80.0, 60.0), (170.0, 5.0)]):
        scene = small_world.scene("train", index)
        triangles = np.concatenate([scene.asset.mesh.triangles, scene.patch.vertices[scene.patch.faces]])
        triangles = triangles.astype(np.float32)
        origins, directions = small_world.camera.rays(np.array([state]))
        ours = RayCaster(triangles).cast(origins[0], directions[0])
        reference_scene = rtcore_scene.EmbreeScene(rtcore.EmbreeDevice())
        TriangleMesh(reference_scene, triangles)
        reference = reference_scene.run(origins[0], directions[0], output=1)
        hit = reference["geomID"] >= 0
        assert hit.any() and (~hit).any()
        assert np.array_equal(ours.face_index, np.where(hit, reference["primID"], -1))
        for got, expected in ((ours.u, reference["u"]), (ours.v, reference["v"]), (ours.distance, reference["tfar"])):
            assert np.array_equal(got[hit], expected[hit])


def test_gradient_reaches_the_patch_texture_only_through_patch_pixels(small_world):
    scene = small_world.scene("train", 0)
    texture = torch.rand(3, 32, 32, requires_grad=True)
    out = small_world.render([scene], np.array([[10.0, 5.0]]), texture)
    patch = out.patch_mask[0, 0] > 0
    assert patch.sum() > 20
    weights = torch.rand(64, 64)
    (grad_on,) = torch.autograd.grad((out.image[0] * weights * patch).sum(), texture, retain_graph=True)
    (grad_off,) = torch.autograd.grad((out.image[0] * weights * ~patch).sum(), texture)
    assert grad_on.abs().sum() > 0
    assert grad_off.abs().sum() == 0


def test_gradient_reaches_the_object_texture(small_world):
    scene = small_world.scene("train", 0, patched=False)
    texture = scene.texture.permute(2, 0, 1)[None].clone().requires_grad_(True)
    out = small_world.render([scene], np.zeros((1, 2)), object_textures=texture)
    out.image.sum().backward()
    assert texture.grad.abs().sum() > 0
    assert texture.grad.abs().sum(1).gt(0).float().mean() < 1  # only texels that are seen


def test_supersampling_antialiases_edges(small_world):
    scene = small_world.scene("train", 2, patched=False)
    sharp = small_world.render([scene], np.zeros((1, 2))).object_mask
    smooth = Renderer(small_world.camera, RenderSettings(supersample=3)).render([scene], np.zeros((1, 2)))
    fractional = ((smooth.object_mask > 0) & (smooth.object_mask < 1)).sum()
    assert ((sharp > 0) & (sharp < 1)).sum() == 0 and fractional > 10
    assert float(smooth.object_mask.sum()) == pytest.approx(float(sharp.sum()), rel=0.1)


def test_patch_texture_required_for_patched_scenes(small_world):
    from reinead.errors import ConfigError

    with pytest.raises(ConfigError, match="patch textures"):
        small_world.render([small_world.scene("train", 0)], np.zeros((1, 2)))


def test_bilinear_lookup_matches_grid_sample_values_and_gradients():
    generator = torch.Generator().manual_seed(0)
    textures = torch.rand(3, 3, 5, 7, generator=generator, requires_grad=True)
    grid = torch.rand(3, 40, 2, generator=generator) * 2.4 - 1.2  # also outside [-1, 1]: border
    reference = torch.nn.functional.grid_sample(textures, grid[:, None], mode="bilinear",
                                                padding_mode="border", align_corners=False)[:, :, 0]
    which = torch.arange(3).repeat_interleave(40)
    ours = sample_bilinear(textures.permute(0, 2, 3, 1), which, grid.reshape(-1, 2))
    assert torch.allclose(ours, reference.permute(0, 2, 1).reshape(-1, 3), atol=1e-6)
    weights = torch.rand(120, 3, generator=generator)
    (expected,) = torch.autograd.grad((reference.permute(0, 2, 1).reshape(-1, 3) * weights).sum(), textures)
    (got,) = torch.autograd.grad((sample_bilinear(textures.permute(0, 2, 3, 1), which, grid.reshape(-1, 2))
                                  * weights).sum(), textures)
    assert torch.allclose(got, expected, atol=1e-5)


@pytest.mark.parametrize("surroundings", [False, True])
def test_the_compiled_interpolation_draws_what_torch_computes(small_world, surroundings):
    """The objects' hits drawn by the compiled `interpolate` stage equal torch's lookups of the
    same textures (passed as object textures, which sends every hit through `sample_bilinear`),
    in a room too (the surroundings' layers and vertex colours), patch seen from behind included."""
    from dataclasses import replace

    from reinead.world.world import World

    world = World(replace(small_world.config, ground=True, distractors=2)) if surroundings else small_world
    scenes = [world.scene("train", i) for i in range(6)]
    states = np.array([[0, 0], [30, 10], [-60, 40], [90, 0], [150, 20], [-170, 5]], np.float64)
    patches = torch.rand(6, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    drawn = world.render(scenes, states, patches)
    own = torch.stack([scene.texture.permute(2, 0, 1) for scene in scenes])
    painted = world.render(scenes, states, patches, object_textures=own)
    for name in ("image", "object_mask", "patch_mask", "depth"):
        assert torch.equal(getattr(drawn, name), getattr(painted, name)), name
    seen = drawn.patch_mask.sum((1, 2, 3))
    assert (seen[:2] > 0).all() and (seen[4:] == 0).all()  # the patch in front, and only its back behind


def test_thousands_of_scenes_share_one_embree_device():
    # A device per scene crashed the process after about a thousand scenes.
    from reinead.world.raycast import RayCaster

    triangle = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    casters = [RayCaster(triangle) for _ in range(1500)]
    origins = np.array([[0.2, 0.2, 1.0]], np.float32)
    hits = casters[-1].cast(origins, np.array([[0, 0, -1.0]], np.float32))
    assert hits.face_index.tolist() == [0] and hits.distance[0] == pytest.approx(1.0)


def directional_derivative_matches(render, textures: list[torch.Tensor], seed: int) -> None:
    """Autograd's derivative of a random weighting of the image along random directions of every
    texture equals the central difference. The image is linear in the textures, so the difference
    is exact up to float rounding and a step of 1 is as good as any."""
    generator = torch.Generator().manual_seed(seed)
    directions = [torch.randn(t.shape, generator=generator) for t in textures]
    leaves = [t.clone().requires_grad_(True) for t in textures]
    image = render(*leaves)
    weights = torch.randn(image.shape, generator=generator)
    gradients = torch.autograd.grad((image * weights).sum(), leaves)
    analytic = sum((g * d).sum() for g, d in zip(gradients, directions, strict=True))
    with torch.no_grad():
        plus = render(*(t + d for t, d in zip(textures, directions, strict=True)))
        minus = render(*(t - d for t, d in zip(textures, directions, strict=True)))
        numeric = ((plus - minus) * weights).sum() / 2
    assert analytic.abs() > 1
    assert float(analytic) == pytest.approx(float(numeric), rel=1e-4)


@pytest.mark.parametrize("supersample", [1, 2])
def test_texture_gradient_matches_finite_differences(small_world, supersample):
    """Object and patch textures of three scenes at once, one texture each, with and without
    supersampling, from views where the patch is seen whole, obliquely and not at all."""
    scenes = [small_world.scene("train", i) for i in range(3)]
    states = np.array([[0.0, 0.0], [40.0, 20.0], [180.0, 0.0]])
    renderer = Renderer(small_world.camera, RenderSettings(supersample=supersample))
    objects = torch.stack([s.texture.permute(2, 0, 1) for s in scenes])
    patches = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(0))

    def render(patch_textures, object_textures):
        return renderer.render(scenes, states, patch_textures, object_textures).image

    directional_derivative_matches(render, [patches, objects], seed=supersample)
    directional_derivative_matches(lambda p: render(p, objects), [patches[0]], seed=5)  # one patch shared


def test_each_scene_reads_only_its_own_textures(small_world):
    """Changing scene 1's patch or object texture changes image 1 and no other (per-scene routing)."""
    scenes = [small_world.scene("train", i) for i in range(3)]
    states = np.array([[0.0, 0.0], [10.0, 5.0], [-10.0, 5.0]])
    objects = torch.stack([s.texture.permute(2, 0, 1) for s in scenes])
    patches = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    before = small_world.render(scenes, states, patches, objects).image
    for changed in (patches.clone(), objects.clone()):
        changed[1] = 1 - changed[1]
        args = (changed, objects) if changed.shape == patches.shape else (patches, changed)
        after = small_world.render(scenes, states, *args).image
        assert (after[1] - before[1]).abs().sum() > 1
        assert torch.equal(after[0], before[0]) and torch.equal(after[2], before[2])


CAMERA_STATES = np.array([[20.0, 10.0], [-30.0, 5.0], [50.0, 40.0], [5.0, 60.0]])
"""Views of four scenes: near the front, to the side, oblique and from above."""


def kept_hits(fragments, scenes, renderer, states: np.ndarray, eps: float) -> tuple[np.ndarray, dict]:
    """The hits that see the same triangle when either angle moves by +-eps (silhouette samples
    carry no gradient by design), and the fragments of the four moved views with each hit's place
    among their hits."""
    from reinead.world.rasterize import rasterize

    kept, moved = np.ones(len(fragments.index), bool), {}
    for axis in range(2):
        for sign in (-1, 1):
            shifted = states.copy()
            shifted[:, axis] += sign * eps
            other = rasterize(scenes, shifted, renderer.camera, renderer.settings, tables=True)
            where = {key: place for place, key in enumerate(other.index.tolist())}
            place = np.array([where.get(key, -1) for key in fragments.index.tolist()])
            same = other.tables.positions[np.maximum(place, 0)] == fragments.tables.positions
            kept &= (place >= 0) & same.all(1)
            moved[axis, sign] = (other, np.maximum(place, 0))
    return kept, moved


def test_the_hits_follow_the_camera_as_finite_differences_of_the_ray_caster_say(small_world):
    """The texture lookups and the shading that `follow_camera` recomputes in torch carry the
    derivative in yaw and pitch of what Embree finds when the camera moves by +-0.05 degrees, on
    every hit that keeps its triangle (98 % of them here). Embree works in float32, whose lookups
    move by about 1e-4 over that step against a resolution of 1e-7, so the two agree to 1e-3 of
    the largest derivative; the forward values are the ray caster's exactly."""
    from reinead.world.follow import follow_camera
    from reinead.world.rasterize import rasterize

    scenes = [small_world.scene("train", i) for i in range(4)]
    renderer, eps = small_world.renderer, 0.05
    fragments = rasterize(scenes, CAMERA_STATES, renderer.camera, renderer.settings, tables=True)
    kept, moved = kept_hits(fragments, scenes, renderer, CAMERA_STATES, eps)
    assert kept.mean() > 0.9
    states = torch.tensor(CAMERA_STATES, requires_grad=True)
    grid, shading = follow_camera(fragments, states, renderer.camera, renderer.settings)
    assert torch.equal(grid, torch.from_numpy(fragments.grid))
    assert torch.equal(shading, torch.from_numpy(fragments.shading))
    generator = torch.Generator().manual_seed(0)
    for name, values in (("grid", grid), ("shading", shading)):
        weights = torch.randn(values.shape, generator=generator) * torch.from_numpy(kept)[:, None]
        (analytic,) = torch.autograd.grad((values * weights).sum(), states, retain_graph=True)
        numeric = np.zeros((4, 2))
        for axis in range(2):
            (plus, at_plus), (minus, at_minus) = moved[axis, 1], moved[axis, -1]
            change = (getattr(plus, name)[at_plus].astype(np.float64) - getattr(minus, name)[at_minus]) / (2 * eps)
            per_hit = (change * weights.numpy()).sum(1)
            numeric[:, axis] = [per_hit[fragments.scene == b].sum() for b in range(4)]
        assert np.abs(numeric).max() > 0.05, name
        assert np.allclose(analytic.numpy(), numeric, atol=1e-3 * np.abs(numeric).max()), (name, analytic, numeric)


def test_an_image_that_follows_the_camera_is_the_same_image_with_the_finite_differences_gradient(small_world):
    """Rendered with `camera_gradient`, the image and its patch-texture gradient are those of the
    plain render, and the image's derivative in the camera state matches finite differences of
    plain renders at +-0.05 degrees on the pixels that keep their triangle. The textures are linear
    ramps, whose bilinear lookups are linear across texels, so no texel edge bends the difference
    quotient; the tolerance is 2 % of the largest derivative (float32 renders)."""
    scenes = [small_world.scene("train", i) for i in range(4)]
    renderer, eps, size = small_world.renderer, 0.05, small_world.camera.image_size
    ramp = torch.linspace(0.1, 0.9, 32)
    objects = torch.stack([ramp[None, :, None] * ramp[None, None, :] * torch.ones(3, 1, 1)] * 4)
    patch = (ramp[None, None, :] * torch.tensor([1.0, 0.5, 0.2])[:, None, None]).expand(3, 32, 32).clone()
    patch.requires_grad_(True)
    states = torch.tensor(CAMERA_STATES, requires_grad=True)
    followed = renderer.render(scenes, states, patch, objects, camera_gradient=True)
    plain = renderer.render(scenes, CAMERA_STATES, patch, objects)
    assert torch.equal(followed.image, plain.image)
    weights = torch.rand(followed.image.shape, generator=torch.Generator().manual_seed(1))
    from reinead.world.rasterize import rasterize

    fragments = rasterize(scenes, CAMERA_STATES, renderer.camera, renderer.settings, tables=True)
    kept, _ = kept_hits(fragments, scenes, renderer, CAMERA_STATES, eps)
    interior = np.zeros(4 * size * size, np.float32)
    interior[fragments.index[kept]] = 1.0
    weights = weights * torch.from_numpy(interior).view(4, 1, size, size)
    (by_state, by_patch) = torch.autograd.grad((followed.image * weights).sum(), (states, patch))
    (plain_by_patch,) = torch.autograd.grad((plain.image * weights).sum(), patch)
    assert torch.equal(by_patch, plain_by_patch)
    numeric = np.zeros((4, 2))
    for axis in range(2):
        shifted = [CAMERA_STATES.copy(), CAMERA_STATES.copy()]
        shifted[0][:, axis] += eps
        shifted[1][:, axis] -= eps
        plus, minus = (renderer.render(scenes, s, patch.detach(), objects).image.double() for s in shifted)
        numeric[:, axis] = (((plus - minus) / (2 * eps)) * weights).sum((1, 2, 3)).numpy()
    assert np.abs(numeric).max() > 0.05
    assert np.allclose(by_state.numpy(), numeric, atol=0.02 * np.abs(numeric).max()), (by_state, numeric)
    with pytest.raises(ConfigError, match="needs the states as a torch tensor"):
        renderer.render(scenes, CAMERA_STATES, patch, objects, camera_gradient=True)


def test_the_camera_gradient_is_the_same_run_to_run(small_world):
    """Rendered again with the same states, the image's gradient in the camera state is the same to
    the bit on two threads (each scene's hits summed in a fixed order), so EAD's training and the
    attacks that follow the camera repeat exactly. Advanced indexing's gradient differed in the
    last bits on most of 8 repeats."""
    scenes = [small_world.scene("train", i % 6) for i in range(16)]
    states = np.column_stack([np.linspace(-30, 30, 16), np.linspace(0, 25, 16)])
    patch = torch.rand(3, 32, 32, generator=torch.Generator().manual_seed(0))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        gradients = []
        for _ in range(8):
            camera = torch.tensor(states, requires_grad=True)
            image = small_world.renderer.render(scenes, camera, patch, camera_gradient=True).image
            weights = torch.rand(image.shape, generator=torch.Generator().manual_seed(1))
            gradients.append(torch.autograd.grad((image * weights).sum(), camera)[0])
    finally:
        torch.set_num_threads(threads)
    assert gradients[0].abs().max() > 0
    assert all(torch.equal(gradient, gradients[0]) for gradient in gradients)


def test_rays_turned_as_they_are_cast_hit_what_the_turned_rays_hit(small_world):
    """`cast(origins, local, turn)` turns the camera's rays into the world inside the tracing loop:
    the hits are those of the rays turned beforehand in float64, up to float32 rounding (a ray
    through a triangle's edge may pick its neighbour, hence the share), and to the bit for a turn
    that rounds nothing (a permutation of the axes)."""
    from reinead.world.camera import pixel_directions

    scene = small_world.scene("train", 0)
    local = pixel_directions(small_world.camera, small_world.camera.image_size)
    for yaw, pitch in [(0.0, 0.0), (35.0, 20.0), (-80.0, 60.0)]:
        rotation = small_world.camera.rotation(yaw, pitch)
        origins = np.broadcast_to((-small_world.camera.distance * rotation[:, 2]).astype(np.float32), local.shape)
        turned = scene.geometry.caster.cast(origins, local, rotation.T.astype(np.float32))
        reference = scene.geometry.caster.cast(origins, (local.astype(np.float64) @ rotation.T).astype(np.float32))
        assert (turned.face_index >= 0).sum() > 100
        assert (turned.face_index == reference.face_index).mean() > 0.995
        same = (turned.face_index == reference.face_index) & (turned.face_index >= 0)
        assert np.allclose(turned.distance[same], reference.distance[same], atol=1e-5)
    swap = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1]], np.float32)  # x <-> y: no rounding
    origins = np.broadcast_to(np.array([0, 0, -1.5], np.float32), local.shape)
    turned = scene.geometry.caster.cast(origins, local, swap)
    reference = scene.geometry.caster.cast(origins, local[:, [1, 0, 2]])
    hit = reference.face_index >= 0  # a miss's barycentrics mean nothing
    assert hit.any() and np.array_equal(turned.face_index, reference.face_index)
    for got, expected in ((turned.u, reference.u), (turned.v, reference.v), (turned.distance, reference.distance)):
        assert np.array_equal(got[hit], expected[hit])


@pytest.mark.parametrize("count", [1, 2, 7])
def test_map_shares_gives_every_result_in_order_from_the_pool(count):
    # One task a worker, each taking every k-th index: the results must come back in index order.
    import threading

    from reinead.world.raycast import WORKER_PREFIX, map_shares

    results = map_shares(lambda index: (index * index, threading.current_thread().name), count)
    assert [square for square, _ in results] == [index * index for index in range(count)]
    assert all(name.startswith(WORKER_PREFIX) for _, name in results)


def test_an_observation_of_bfloat16_patches_is_the_float32_render(small_world):
    # The compiled stage draws float32 texels; textures of another float type are read as float32
    # (the checks too: numpy has no bfloat16), so the image is that of their float32 values.
    scenes = [small_world.scene("train", i) for i in range(3)]
    states = np.array([[0, 0], [30, 10], [-20, 25]], np.float64)
    patches = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(2)).bfloat16()
    with torch.no_grad():
        low = small_world.render(scenes, states, patches)
        full = small_world.render(scenes, states, patches.float())
    assert torch.equal(low.image, full.image) and low.patch_mask.sum() > 0
