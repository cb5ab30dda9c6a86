"""EfficientNet-Lite0 in plain torch: its layout against the published network, its ImageNet
weights (the efficientnet extra) naming what two photographs show, and the backbone around it."""

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from reinead.errors import ConfigError
from reinead.models import efficientnet
from reinead.models.backbone import create_backbone
from reinead.train.backbone import BackboneConfig, build_backbone

PICTURES = Path(__file__).parent / "data"
IMAGENET_CLASSES = {"chelsea": {281, 282, 285}, "coffee": {967}}
"""ImageNet's indices of what each picture shows: a tabby, tiger or Egyptian cat; an espresso."""


def picture(name: str) -> torch.Tensor:
    array = np.asarray(Image.open(PICTURES / f"{name}.jpg").convert("RGB"), np.float32) / 255.0
    return torch.from_numpy(array).permute(2, 0, 1)[None]


def with_extra() -> Path:
    try:
        return efficientnet.pretrained_weights()
    except ConfigError as error:
        pytest.skip(f"the efficientnet extra is not installed: {error}")


def test_the_network_has_efficientnet_lite0s_layout():
    """4,652,008 parameters, timm's figure for efficientnet_lite0 with 1,000 classes; 296 tensors
    in its state dict, as the published weights hold; 1,280 features."""
    network = efficientnet.EfficientNetLite0()
    assert sum(p.numel() for p in network.parameters()) == 4_652_008
    assert len(network.state_dict()) == 296
    assert network.features(torch.rand(2, 3, 64, 64)).shape == (2, 1280)


def test_imagenet_weights_name_a_cat_and_an_espresso():
    network = efficientnet.EfficientNetLite0()
    efficientnet.load_in_order(network, torch.load(with_extra(), weights_only=True), skip_head=False)
    backbone = create_backbone("efficientnet_lite0", 1000, input_size=224).eval()
    backbone.network.load_state_dict(network.state_dict())
    for name, classes in IMAGENET_CLASSES.items():
        with torch.no_grad():
            probabilities = backbone(picture(name)).softmax(-1)[0]
        assert int(probabilities.argmax()) in classes and probabilities.max() > 0.4, name


def test_training_starts_from_the_imagenet_features_with_a_head_of_the_tasks_outputs():
    with_extra()
    started = build_backbone(BackboneConfig(name="efficientnet_lite0", weights="imagenet"), 7, pretrained=True)
    reference = efficientnet.EfficientNetLite0()
    efficientnet.load_in_order(reference, torch.load(with_extra(), weights_only=True), skip_head=False)
    assert torch.equal(started.network.features[0].weight, reference.features[0].weight)
    assert started.network.classifier.weight.shape == (7, 1280)
    untrained = build_backbone(BackboneConfig(name="efficientnet_lite0", weights="imagenet"), 7)
    assert not torch.equal(untrained.network.features[0].weight, reference.features[0].weight)


def test_images_are_resized_to_the_input_size_with_their_gradient():
    backbone = create_backbone("efficientnet_lite0", 3, input_size=96).eval()
    images = torch.rand(2, 3, 64, 64, requires_grad=True)
    resized = torch.nn.functional.interpolate(images.detach(), size=(96, 96), mode="bilinear", align_corners=False)
    features = backbone.forward_features(images)
    assert torch.allclose(features, backbone.forward_features(resized), atol=1e-6)
    features.sum().backward()
    assert images.grad.abs().sum() > 0


def test_pretrained_weights_that_do_not_fit_are_refused_by_name(tmp_path):
    with pytest.raises(ConfigError, match="starts from random weights only"):
        build_backbone(BackboneConfig(weights="imagenet"), 3, pretrained=True)
    torch.save({"conv.weight": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="hold 1 tensors"):
        create_backbone("efficientnet_lite0", 3).load_pretrained(str(tmp_path / "other.pt"))
    with pytest.raises(ConfigError, match="does not exist"):
        create_backbone("efficientnet_lite0", 3).load_pretrained(str(tmp_path / "missing.pt"))
    with pytest.raises(ConfigError, match=r"backbone\.input_size"):
        BackboneConfig(input_size=4)
