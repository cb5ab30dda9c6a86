"""SAC and PatchZero: the segmenter learns the patch mask, the defenses remove what it marks,
the box completion is right on hand-made masks, and the straight-through backward reaches the patch."""

import numpy as np
import pytest
import torch
from torch import nn

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment
from reinead.defenses.patchzero import PatchZero
from reinead.defenses.sac import SAC, complete_to_boxes
from reinead.errors import ConfigError
from reinead.models.backbone import create_backbone, freeze
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.tasks import Classification
from reinead.train.segmenter import SegmenterConfig, train_segmenter
from reinead.world.dynamics import OrbitDynamics

STATES = np.array([[0.0, 0.0], [20.0, 10.0], [-30.0, 25.0]])


class OracleSegmenter(nn.Module):
    """Logits that say exactly what `truth` (B x 1 x H x W patch coverage) says, whatever the image."""

    def __init__(self, truth: torch.Tensor) -> None:
        super().__init__()
        self.truth = truth
        self.device = torch.device("cpu")

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return 20.0 * (2.0 * (self.truth > 0.5).float() - 1.0)


class RednessSegmenter(nn.Module):
    """Logits that rise steeply with red over green: a differentiable segmenter whose gradient is
    large enough to weigh in the straight-through estimator's backward pass."""

    device = torch.device("cpu")

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return 8.0 * (images[:, :1] - images[:, 1:2])


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Convolutions this small run faster on one intra-op thread, and many times faster on shared cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def parts():
    """An untrained frozen backbone (its weights do not matter here), the task, the dynamics."""
    torch.manual_seed(0)
    return freeze(create_backbone("small_cnn", 3)), Classification(3), OrbitDynamics()


@pytest.fixture(scope="module")
def patches(small_world):
    """One noise texture for each of the three test scenes."""
    size = small_world.config.patch_texture_size
    return torch.rand(3, 3, size, size, generator=torch.Generator().manual_seed(0))


@pytest.fixture(scope="module")
def rendered(small_world, patches):
    """Three patched test scenes and their render from `STATES`."""
    scenes = [small_world.scene("test", i) for i in range(3)]
    return scenes, small_world.render(scenes, STATES, patches)


def test_segmenter_shapes_and_refusals():
    assert PatchSegmenter(width=4, levels=3)(torch.rand(2, 3, 64, 64)).shape == (2, 1, 64, 64)
    with pytest.raises(ConfigError, match="divisible by 8"):
        PatchSegmenter(width=4, levels=3)(torch.rand(1, 3, 60, 60))
    with pytest.raises(ConfigError, match="levels"):
        PatchSegmenter(levels=5)
    with pytest.raises(ConfigError, match="unknown segmenter patches"):
        SegmenterConfig(patches="uniform")


def test_trained_segmenter_finds_the_patch_far_above_chance(small_world, parts):
    backbone, task, dynamics = parts
    config = SegmenterConfig(epochs=6, views_per_instance=16, batch_size=16, lr=1e-2)
    segmenter, metrics = train_segmenter(small_world, backbone, task, dynamics, config)
    assert not segmenter.training and not any(p.requires_grad for p in segmenter.parameters())
    # all-ones scores the patch share, all-zeros scores 0
    assert metrics["test_iou"] > max(0.4, 5 * metrics["test_patch_share"]), metrics


def test_eot_patches_train_a_segmenter(small_world, parts):
    backbone, task, dynamics = parts
    config = SegmenterConfig(patches="eot", eot_steps=1, eot_samples=1, epochs=1, views_per_instance=2)
    segmenter, metrics = train_segmenter(small_world, backbone, task, dynamics, config)
    assert isinstance(segmenter, PatchSegmenter) and 0.0 <= metrics["test_iou"] <= 1.0
    assert metrics["seconds"] >= metrics["attack_seconds"] > 0


def test_box_completion_drops_specks_and_boxes_each_region():
    mask = torch.zeros(2, 1, 12, 12, dtype=torch.bool)
    mask[0, 0, 1:4, 1] = mask[0, 0, 3, 1:5] = True  # an L: its box is rows 1-3, cols 1-4
    mask[0, 0, 8:11, 7:9] = True  # a block of 6
    mask[0, 0, 6, 11] = True  # a speck
    expected = torch.zeros_like(mask)
    expected[0, 0, 1:4, 1:5] = expected[0, 0, 8:11, 7:9] = True
    assert torch.equal(complete_to_boxes(mask, min_area=2, margin=0), expected)
    grown = torch.zeros_like(mask)
    grown[0, 0, 0:5, 0:6] = grown[0, 0, 7:12, 6:10] = True  # margin 1, clipped at the border
    assert torch.equal(complete_to_boxes(mask, min_area=2, margin=1), grown)
    assert not complete_to_boxes(mask, min_area=7, margin=0)[0, 0, 8:11, 7:9].any()


def test_oracle_masks_remove_exactly_the_patch(small_world, parts, rendered):
    backbone, task, dynamics = parts
    scenes, output = rendered
    images, truth = output.image, output.patch_mask > 0.5
    assert truth.flatten(1).any(1).all()
    oracle = OracleSegmenter(output.patch_mask)
    zero = PatchZero(Embodiment(small_world, backbone, task, dynamics), oracle, "pz_dagger").preprocess(images)
    mean = images.mean(dim=(2, 3), keepdim=True).expand_as(images)
    patch = truth.expand_as(images)
    assert torch.allclose(zero[patch], mean[patch]) and torch.equal(zero[~patch], images[~patch])
    sac = SAC(Embodiment(small_world, backbone, task, dynamics), oracle, margin=0).preprocess(images)
    box = torch.zeros_like(truth)
    for b in range(len(scenes)):
        rows, cols = torch.nonzero(truth[b, 0], as_tuple=True)
        box[b, 0, rows.min():rows.max() + 1, cols.min():cols.max() + 1] = True
    box = box.expand_as(images)
    assert torch.equal(sac[box], torch.zeros_like(sac[box])) and torch.equal(sac[~box], images[~box])
    assert box.sum() > patch.sum()  # the completion removes more than the patch


@pytest.mark.parametrize("defense_class", [SAC, PatchZero])
def test_straight_through_gradient_reaches_the_patch(small_world, parts, rendered, patches, defense_class):
    backbone, task, dynamics = parts
    scenes, _ = rendered
    torch.manual_seed(1)
    body = Embodiment(small_world, backbone, task, dynamics)
    defense = defense_class(body, freeze_segmenter(PatchSegmenter(width=4)))
    patches = patches.clone().requires_grad_(True)
    response = defense.respond(scenes, patches, STATES)
    assert response.outputs.shape == (1, 3, 3) and response.actions.shape == (0, 3, 2)
    (gradient,) = torch.autograd.grad(response.outputs.sum(), patches)
    assert gradient.abs().sum() > 0
    images = small_world.render(scenes, STATES, patches).image
    (through_segmenter,) = torch.autograd.grad(defense.removal_mask(images).sum(), patches)
    assert through_segmenter.abs().sum() > 0


@pytest.mark.parametrize("defense_class", [SAC, PatchZero])
def test_straight_through_gradient_is_the_chain_rule_with_a_soft_mask(small_world, parts, rendered, defense_class):
    """The removal's backward pass, written out by hand: for z = x (1 - m) + fill(x) m with the hard
    mask m held fixed, plus BPDA's identity through the removed pixels, plus the mask's own term,
    where m's gradient is that of the segmenter's probabilities p:
    dL/dx = dL/dz (1 - m) + dL/dz m + (fill's path) + dp/dx^T sum_c (fill - x) dL/dz."""
    backbone, task, dynamics = parts
    defense = defense_class(Embodiment(small_world, backbone, task, dynamics), RednessSegmenter(), threshold=0.7)
    images = rendered[1].image.detach()
    weights = torch.randn(3, 3, generator=torch.Generator().manual_seed(2))

    def loss(z):
        return (backbone(z) * weights).sum()

    x = images.clone().requires_grad_(True)
    (actual,) = torch.autograd.grad(loss(defense.preprocess(x)), x)
    x = images.clone().requires_grad_(True)
    with torch.no_grad():
        hard = defense.removal_mask(images)
    assert 0 < hard.mean() < 1  # some pixels are removed, not all
    z = x * (1 - hard) + defense.fill(x) * hard
    direct, gz = torch.autograd.grad(loss(z), (x, z))
    probabilities = torch.sigmoid(defense.segmenter(x))
    (through_mask,) = torch.autograd.grad((probabilities * ((defense.fill(x) - x) * gz).sum(1, keepdim=True)
                                           .detach()).sum(), x)
    assert through_mask.abs().sum() > 0.1 * direct.abs().sum()  # the mask's term carries weight
    removed = gz * hard  # BPDA: the replaced pixels pass their gradient on as if kept
    assert removed.abs().sum() > 0.05 * direct.abs().sum()
    torch.testing.assert_close(actual, direct + removed + through_mask, rtol=1e-4, atol=1e-6)


def test_straight_through_is_hard_forward_and_soft_backward():
    soft = torch.tensor([0.2, 0.7, 0.9], requires_grad=True)
    hard = (soft > 0.5).float()
    value = straight_through(hard, soft)
    assert torch.equal(value, hard)
    (value * torch.tensor([1.0, 2.0, 3.0])).sum().backward()
    assert torch.equal(soft.grad, torch.tensor([1.0, 2.0, 3.0]))


def test_names_and_threshold_are_validated(small_world, parts):
    backbone, task, dynamics = parts
    segmenter = freeze_segmenter(PatchSegmenter(width=4))
    assert SAC(Embodiment(small_world, backbone, task, dynamics), segmenter, "sac_dagger").name == "sac_dagger"
    with pytest.raises(ConfigError, match="sac or sac_dagger"):
        SAC(Embodiment(small_world, backbone, task, dynamics), segmenter, "pz")
    with pytest.raises(ConfigError, match="threshold"):
        PatchZero(Embodiment(small_world, backbone, task, dynamics), segmenter, threshold=1.0)
