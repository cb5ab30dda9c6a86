"""The passive baselines: JPEG and LGS purify and pass gradients straight through (BPDA), ROA
finds worse occlusions than chance, DOA fine-tuning resists it, and all answer like a defender."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reinead.defenses.base import Embodiment, Undefended
from reinead.defenses.calibration import clean_training_views
from reinead.defenses.doa import DOA
from reinead.defenses.jpeg import JPEG, jpeg_roundtrip
from reinead.defenses.lgs import LGS, calibrate_threshold, normalised_gradient, smooth, window_means
from reinead.defenses.pad import PAD, PADLevels, calibrate_levels, fused_map, locate_patch, mutual_information
from reinead.defenses.registry import JPEGSettings, LGSSettings, PADSettings
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone, SmallCNN, freeze
from reinead.tasks import Classification
from reinead.train.backbone import view_dataset
from reinead.train.doa import GREY, DOAConfig, rectangle_masks, roa_accuracy, roa_images, train_doa
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

QUICK_ROA = DOAConfig(pgd_steps=5, batch_size=96)
"""ROA as the tests attack with: fewer PGD steps, all 96 test views in one batch."""


class LinearBackbone(Backbone):
    """A linear map of the pixels: its input gradient is the same at every image, so the
    gradients of two pipelines can be compared exactly."""

    def __init__(self, num_outputs: int, side: int) -> None:
        super().__init__()
        self.head = torch.nn.Linear(3 * side * side, num_outputs)
        self.num_features = 3 * side * side

    def forward_features(self, images):
        return images.to(self.device).flatten(1)

    def forward_head(self, features):
        return self.head(features)


@pytest.fixture(scope="module")
def clean(small_backbone):
    return small_backbone


@pytest.fixture(scope="module")
def doa(small_world, clean):
    task, backbone = clean
    config = DOAConfig(epochs=3, views_per_instance=16, batch_size=16, lr=1e-3, pgd_steps=3, test_views=1)
    return train_doa(small_world, backbone, task, OrbitDynamics(), config)


@pytest.fixture(scope="module")
def test_views(small_world):
    task = Classification(len(small_world.class_names))
    return view_dataset(small_world, task, "test", 16, OrbitDynamics(), np.random.default_rng(7))  # 96 images


def smooth_image(side: int = 64) -> torch.Tensor:
    """1 x 3 x side x side: a slow diagonal ramp, different in each channel."""
    ramp = torch.linspace(0.2, 0.8, side)
    return torch.stack([(ramp[:, None] + ramp[None, :]) / 2, ramp[None, :].expand(side, side),
                        ramp[:, None].expand(side, side)])[None]


def patch_gradient(defense, scenes, patches) -> torch.Tensor:
    patches = patches.clone().requires_grad_(True)
    outputs = defense.respond(scenes, patches, np.zeros((len(scenes), 2))).outputs
    (gradient,) = torch.autograd.grad(outputs.sum(), patches)
    return gradient


def test_jpeg_changes_images_slightly(small_world):
    scenes = [small_world.scene("test", i, patched=False) for i in range(4)]
    images = small_world.render(scenes, np.zeros((4, 2))).image
    compressed = jpeg_roundtrip(images, 75)
    assert compressed.shape == images.shape and compressed.dtype == images.dtype
    difference = (compressed - images).abs().mean().item()
    assert 1e-4 < difference < 0.02
    assert (jpeg_roundtrip(images, 10) - images).abs().mean().item() > difference  # lower quality, larger change


@pytest.mark.parametrize("purifier", [JPEG, LGS, PAD])
def test_bpda_gradient_is_the_identity(small_world, noise_patch, purifier):
    """The purified image in the forward pass, the undefended pipeline's gradient in the backward
    pass (BPDA), compared exactly through a linear backbone."""
    torch.manual_seed(0)
    backbone = freeze(LinearBackbone(3, small_world.config.image_size))
    task, dynamics = Classification(3), OrbitDynamics()
    scenes = [small_world.scene("test", i) for i in range(3)]
    patches = noise_patch.expand(3, -1, -1, -1)
    body = Embodiment(small_world, backbone, task, dynamics)
    settings = {JPEG: JPEGSettings(), LGS: LGSSettings(), PAD: PADSettings(share=0.05)}[purifier]  # PAD: marks some
    undefended, defense = Undefended(body), settings.build(body)
    with torch.no_grad():
        assert not torch.allclose(defense.predict(scenes, patches, np.zeros((3, 2))),
                                  undefended.predict(scenes, patches, np.zeros((3, 2))))
    images = small_world.render(scenes, np.zeros((3, 2)), patches).image
    if purifier is JPEG:
        expected = jpeg_roundtrip(images, 75)
    elif purifier is LGS:
        expected = smooth(images, defense.window, defense.overlap, defense.threshold, defense.factor)
    else:
        expected = images * (1 - locate_patch(images, defense.levels))
    assert torch.equal(defense.preprocess(images), expected)  # the forward value is the purifier's
    gradient = patch_gradient(defense, scenes, patches)
    assert gradient.abs().sum() > 0
    torch.testing.assert_close(gradient, patch_gradient(undefended, scenes, patches), rtol=1e-5, atol=1e-7)


def test_mutual_information_by_hand():
    """Two equiprobable values: a copy shares log 2 nats, an independent pairing none."""
    first = torch.tensor([0, 0, 1, 1])
    assert mutual_information(first, first).item() == pytest.approx(np.log(2))
    assert mutual_information(first, torch.tensor([0, 1, 0, 1])).item() == pytest.approx(0.0, abs=1e-7)


def test_mutual_information_of_each_group_is_its_own_histograms():
    """Batched over groups, each group's figure is the sum over its own joint histogram's bins."""
    generator = torch.Generator().manual_seed(0)
    first = torch.randint(0, 4, (2, 3, 64), generator=generator)
    second = torch.where(torch.rand(2, 3, 64, generator=generator) < 0.5, first,
                         torch.randint(0, 16, (2, 3, 64), generator=generator))
    information = mutual_information(first, second)
    for index in np.ndindex(2, 3):
        joint = np.histogram2d(first[index].numpy(), second[index].numpy(), bins=16, range=[[0, 16], [0, 16]])[0] / 64
        outer = joint.sum(1, keepdims=True) * joint.sum(0, keepdims=True)
        expected = (joint[joint > 0] * np.log(joint[joint > 0] / outer[joint > 0])).sum()
        assert information[index].item() == pytest.approx(expected, rel=1e-6)


def first_views(world: World, split: str, patched: bool, count: int = 6, views: int = 4):
    """The render of `count` scenes of a split from `views` first views each, drawn as an
    evaluation draws them, where `patched` with patches of saturated noise (each texel 0 or 1 in
    each channel: dense, as a PGD patch is, whose texels sit at the bounds)."""
    scenes = [world.scene(split, i % world.num_scenes(split), patched=patched) for i in range(count * views)]
    states = OrbitDynamics().initial_states(np.random.default_rng(3), len(scenes))
    noise = torch.rand(len(scenes), 3, 32, 32, generator=torch.Generator().manual_seed(0))
    patches = (noise < 0.5).float() if patched else None
    return world.render(scenes, states, patches)


def test_pad_leaves_clean_renders_whole_and_removes_most_of_a_patch(small_world):
    """At its default levels (chosen on the quick run's clean training renders) PAD masks almost
    nothing of a clean render, the object included, and nearly all of a noise patch's pixels; a pixel it
    marks is patch many times as often as one drawn at random. A per-image percentile (the
    reference's 80th, without SAM's refinement) masked a fifth of every clean render."""
    pad = PADSettings().build(Embodiment(small_world, None, Classification(3), OrbitDynamics()))
    clean = first_views(small_world, "test", patched=False)
    masked = locate_patch(clean.image, pad.levels).bool()
    assert masked.float().mean() < 0.01
    assert masked[clean.object_mask > 0.5].float().mean() < 0.03
    patched = first_views(small_world, "test", patched=True)
    found, truth = locate_patch(patched.image, pad.levels).bool(), patched.patch_mask > 0.5
    assert (found & truth).sum() / truth.sum() > 0.9
    assert (found & truth).sum() / found.sum() > 5 * truth.float().mean()


def test_pad_levels_come_from_clean_training_renders_alone(small_world):
    """Calibrated on clean training renders, the threshold is exceeded by the share of their pixels
    asked for, and PAD at those levels leaves clean test renders nearly whole and finds a patch."""
    training = first_views(small_world, "train", patched=False).image
    levels = calibrate_levels(training, share=0.002)
    above = fused_map(training, levels.independence_scale, levels.heterogeneity_scale) > levels.threshold
    assert above.float().mean().item() == pytest.approx(0.002, abs=2e-4)
    assert locate_patch(first_views(small_world, "test", patched=False).image, levels).mean() < 0.01
    patched = first_views(small_world, "test", patched=True)
    truth = patched.patch_mask > 0.5
    assert locate_patch(patched.image, levels).bool()[truth].float().mean() > 0.9
    body = Embodiment(small_world, None, Classification(3), OrbitDynamics())
    with pytest.raises(ConfigError, match="positive"):
        PAD(body, PADLevels(0.5, 0.01, 0.0))
    with pytest.raises(ConfigError, match="share"):
        calibrate_levels(training, share=1.0)


def test_the_purifiers_calibrate_on_clean_training_views_alone(small_world, monkeypatch):
    """PAD and LGS set their thresholds on clean views of the training split, never the held-out
    scenes an evaluation judges, every training scene once where there are enough; the threshold
    given in LGS's settings is taken as it is."""
    asked = []
    scene = small_world.scene
    monkeypatch.setattr(small_world, "scene", lambda split, index, **kw: asked.append((split, index, kw)) or
                        scene(split, index, **kw))
    body = Embodiment(small_world, SmallCNN(3), Classification(3), OrbitDynamics())
    views = clean_training_views(body, small_world.num_scenes("train"))
    side = small_world.config.image_size
    assert views.shape == (small_world.num_scenes("train"), 3, side, side)
    assert sorted(index for _, index, _ in asked) == list(range(small_world.num_scenes("train")))
    asked.clear()
    PADSettings().build(body), LGSSettings().build(body)
    assert asked and {split for split, _, _ in asked} == {"train"}
    assert all(kw == {"patched": False} for _, _, kw in asked)
    asked.clear()
    assert LGSSettings(threshold=0.1).build(body).threshold == 0.1 and asked == []


def test_lgs_leaves_a_linear_ramp_alone():
    image = smooth_image()
    torch.testing.assert_close(smooth(image, 3, 1, 0.1, 2.3), image)


def test_lgs_suppresses_a_noise_square(small_world):
    image = smooth_image()
    inside = torch.zeros(1, 1, 64, 64, dtype=torch.bool)
    inside[..., 20:36, 24:40] = True
    noise = torch.rand(image.shape, generator=torch.Generator().manual_seed(0))
    noisy = torch.where(inside, noise, image)
    lgs = LGSSettings().build(Embodiment(small_world, SmallCNN(3), Classification(3), OrbitDynamics()))
    assert (lgs.window, lgs.overlap) == (3, 1)  # 15 and 5 of 299 pixels, at 64
    change = (lgs.preprocess(noisy) - noisy).abs().mean(1, keepdim=True)
    border = torch.nn.functional.max_pool2d(inside.float(), 7, 1, 3).bool() & ~inside  # windows straddle the edge
    assert change[inside].mean() > 0.2
    assert change[~inside & ~border].mean() < 0.01
    assert change[inside].mean() > 50 * change[~inside & ~border].mean()


def test_lgs_leaves_a_clean_render_alone_and_damps_a_patch(small_world):
    """At its default threshold (chosen on the quick run's clean training renders) LGS barely
    touches a clean render's object, and damps a dense patch by about half: at the published 0.1
    it also blacked out the outline of the object, a fifth of a 64 x 64 render."""
    lgs = LGSSettings().build(Embodiment(small_world, SmallCNN(3), Classification(3), OrbitDynamics()))

    def damped(output, where):
        """The share of the region's brightness LGS takes away."""
        before, after = output.image.sum(1, keepdim=True), lgs.preprocess(output.image).sum(1, keepdim=True)
        return 1 - after[where].sum() / before[where].sum()

    clean = first_views(small_world, "test", patched=False)
    patched = first_views(small_world, "test", patched=True)
    assert damped(clean, clean.object_mask > 0.5) < 0.05
    assert damped(patched, patched.patch_mask > 0.5) > 0.4
    published = smooth(clean.image, lgs.window, lgs.overlap, 0.1, lgs.factor)
    assert 1 - published.sum() / clean.image.sum() > 3 * (1 - lgs.preprocess(clean.image).sum() / clean.image.sum())


def test_lgs_threshold_is_exceeded_by_the_share_of_clean_windows_asked_for(small_world):
    training = first_views(small_world, "train", patched=False).image
    threshold = calibrate_threshold(training, 3, 1, share=0.02)
    means = window_means(normalised_gradient(training), 3, 1)
    assert (means > threshold).float().mean().item() == pytest.approx(0.02, abs=2e-3)
    with pytest.raises(ConfigError, match="share"):
        calibrate_threshold(training, 3, 1, share=0.0)


def test_lgs_refuses_bad_settings(small_world):
    with pytest.raises(ConfigError):
        LGS(Embodiment(small_world, SmallCNN(3), Classification(3), OrbitDynamics()), 3, 3, 0.1, 2.3)
    with pytest.raises(ConfigError):
        JPEG(Embodiment(small_world, SmallCNN(3), Classification(3), OrbitDynamics()), quality=0)
    with pytest.raises(ConfigError):
        DOAConfig(rectangle=1.5)


def test_rectangle_masks():
    masks = rectangle_masks(torch.tensor([[0, 0], [10, 20]]), 4, 32, 32)
    assert masks.shape == (2, 1, 32, 32) and masks.sum(dim=(1, 2, 3)).tolist() == [16.0, 16.0]
    assert masks[1, 0, 10:14, 20:24].all()


def test_roa_beats_a_grey_rectangle_at_random(clean, test_views):
    task, backbone = clean
    images, labels = test_views
    attacked = roa_images(backbone, task, images, labels, QUICK_ROA)
    changed = (attacked != images).any(1)
    side = round(QUICK_ROA.rectangle * 64)
    assert attacked.min() >= 0 and attacked.max() <= 1
    assert changed.flatten(1).sum(1).max() <= side * side  # only inside one rectangle
    corners = torch.randint(0, 64 - side + 1, (len(images), 2), generator=torch.Generator().manual_seed(0))
    masks = rectangle_masks(corners, side, 64, 64)
    grey = images * (1 - masks) + GREY * masks
    with torch.no_grad():
        assert task.loss(backbone(attacked), labels).mean() > task.loss(backbone(grey), labels).mean() + 1.0


def test_doa_resists_roa_better_than_the_clean_backbone(clean, doa, test_views):
    """At this scale ROA leaves the clean backbone about 17% right and DOA (seeds 0 to 3) 30 to 43%."""
    task, backbone = clean
    images, labels = test_views
    fine_tuned, metrics = doa
    assert set(metrics) == {"clean_test_accuracy", "roa_test_accuracy", "seconds"}
    assert not any(parameter.requires_grad for parameter in fine_tuned.parameters())
    assert not any(parameter.requires_grad for parameter in backbone.parameters())  # the original is untouched
    before = roa_accuracy(backbone, task, images, labels, QUICK_ROA)
    assert roa_accuracy(fine_tuned, task, images, labels, QUICK_ROA) > before + 0.1


def test_every_defense_answers_and_passes_gradients(small_world, clean, doa, noise_patch):
    task, backbone = clean
    dynamics = OrbitDynamics()
    body = Embodiment(small_world, backbone, task, dynamics)
    defenses = [JPEG(body), LGSSettings().build(body), PADSettings().build(body),
                DOA(Embodiment(small_world, doa[0], task, dynamics))]
    scenes = [small_world.scene("test", i) for i in range(4)]
    patches = noise_patch.expand(4, -1, -1, -1)
    for defense in defenses:
        response = defense.respond(scenes, patches.clone().requires_grad_(True), np.zeros((4, 2)))
        assert response.outputs.shape == (1, 4, 3) and response.beliefs.shape == (1, 4, backbone.num_features)
        assert response.actions.shape == (0, 4, 2)
        assert patch_gradient(defense, scenes, patches).abs().sum() > 0, defense.name
