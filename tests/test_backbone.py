"""The backbone registry: the default CNN, local weights, refusals, and a timm model when timm loads."""

import pytest
import torch

from reinead.errors import ConfigError
from reinead.models.backbone import create_backbone, freeze
from reinead.models.defender import ActiveDefender


def test_small_cnn_shapes_and_frozen_parameters():
    backbone = freeze(create_backbone("small_cnn", 5))
    images = torch.rand(2, 3, 64, 64)
    assert backbone.forward_features(images).shape == (2, backbone.num_features)
    assert backbone(images).shape == (2, 5)
    assert not any(p.requires_grad for p in backbone.parameters()) and not backbone.training


def test_weights_come_from_a_local_file(tmp_path):
    source = create_backbone("small_cnn", 3)
    torch.save(source.state_dict(), tmp_path / "w.pt")
    loaded = create_backbone("small_cnn", 3, tmp_path / "w.pt")
    assert all(torch.equal(a, b) for a, b in zip(source.state_dict().values(), loaded.state_dict().values(),
                                                 strict=True))
    with pytest.raises(ConfigError, match="does not exist"):
        create_backbone("small_cnn", 3, tmp_path / "missing.pt")
    (tmp_path / "torn.pt").write_bytes((tmp_path / "w.pt").read_bytes()[:100])
    with pytest.raises(ConfigError, match=r"torn\.pt is not a torch checkpoint"):
        create_backbone("small_cnn", 3, tmp_path / "torn.pt")
    with pytest.raises(ConfigError, match="does not fit this model"):  # weights of a 3-class head for 5 classes
        create_backbone("small_cnn", 5, tmp_path / "w.pt")


def test_unknown_backbone_is_refused():
    with pytest.raises(ConfigError, match="unknown backbone 'vgg99'"):
        create_backbone("vgg99", 3)


def test_a_small_timm_model_runs_through_the_defender():
    pytest.importorskip("timm", reason="timm (and a torchvision matching this torch build) is not installed")
    backbone = freeze(create_backbone("timm:resnet10t", 4))
    features = backbone.forward_features(torch.rand(2, 3, 64, 64))
    defender = ActiveDefender(backbone.num_features, 4, (10.0, 10.0), (-35.0, 0.0), (35.0, 30.0)).eval()
    out, _ = defender.step(features, torch.zeros(2, 2), torch.zeros(2, 2))
    assert out.outputs.shape == (2, 4) and out.action_mean.abs().max() <= 10
