"""Backbones: the frozen visual feature extractors of Rein-EAD, registered by name.

Like timm's models, a backbone exposes `forward_features` (images to a feature vector),
`forward_head` (features to the task's outputs) and `num_features`. The default is a small
CNN trained here on clean renders (`train.backbone`); `efficientnet_lite0` is EfficientNet-Lite0 in
plain torch, which starts from ImageNet weights (`load_pretrained("imagenet")`, the optional extra)
and is fine-tuned on the world's views, as the paper's backbones are; `timm:NAME` builds any timm
model with `pretrained=False` (weights only from a local file, nothing is downloaded).
Images enter as B x 3 x H x W floats in [0, 1]; each backbone normalises them itself, after
resizing them to its `input_size` where one is set (an ImageNet network sees objects at the size
it learned them, not at the render's 64 pixels).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from reinead.errors import ConfigError
from reinead.io import load_checkpoint, load_state
from reinead.models.efficientnet import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    EfficientNetLite0,
    load_in_order,
    pretrained_weights,
)


class Backbone(nn.Module):
    """A feature extractor with a linear head; `input_size` (None: as rendered) is the side its
    network sees images at (`sized`)."""

    num_features: int
    input_size: int | None = None

    @property
    def device(self) -> torch.device:
        """Where the parameters live; images rendered on the CPU are moved there."""
        return next(self.parameters()).device

    def sized(self, images: torch.Tensor) -> torch.Tensor:
        """The images on the backbone's device at `input_size` (bilinear, so gradients pass)."""
        images = images.to(self.device)
        if self.input_size is None or images.shape[-2:] == (self.input_size, self.input_size):
            return images
        return F.interpolate(images, size=(self.input_size, self.input_size), mode="bilinear", align_corners=False)

    def register_normalisation(self, mean: Sequence[float], std: Sequence[float]) -> None:
        """Keep the per-channel mean and std the network's weights were trained with (`normalised`)."""
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1))

    def normalised(self, images: torch.Tensor) -> torch.Tensor:
        """The images `sized` and normalised by the registered mean and std."""
        return (self.sized(images) - self.mean) / self.std

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        """B x num_features features of B x 3 x H x W images in [0, 1], on the backbone's device."""
        raise NotImplementedError

    def load_pretrained(self, weights: str) -> None:
        """Start from pretrained weights of the network (`weights`: a known name or a file's path),
        the head left for the task's outputs; refused by backbones that have none."""
        raise ConfigError(f"backbone {type(self).__name__} starts from random weights only: leave backbone.weights "
                          "unset, or choose efficientnet_lite0 or timm:NAME")

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        """B x num_outputs outputs of the features."""
        raise NotImplementedError

    def classifier_weight(self) -> torch.Tensor:
        """num_outputs x num_features weight of the linear head (what `CosineClassifier` scores by)."""
        return self.classifier().weight

    def classifier(self) -> nn.Linear:
        """The linear head, features to outputs (what `forward_head` applies)."""
        raise NotImplementedError

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_head(self.forward_features(images))


def _block(channels_in: int, channels_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(channels_in, channels_out, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(channels_out),
        nn.ReLU(inplace=True),
    )


class SmallCNN(Backbone):
    """Four stages of two 3 x 3 convolutions, each halving the resolution, then average pooling."""

    def __init__(self, num_outputs: int, width: int = 32) -> None:
        super().__init__()
        widths = (width, 2 * width, 4 * width, 4 * width)
        layers, channels = [], 3
        for out in widths:
            layers += [_block(channels, out, 2), _block(out, out, 1)]
            channels = out
        self.features = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head = nn.Linear(channels, num_outputs)
        self.num_features = channels
        # oneDNN's convolutions run 1.1 to 1.9 times faster channels last on the development machine.
        self.to(memory_format=torch.channels_last)

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.features(((self.sized(images) - 0.5) / 0.25).contiguous(memory_format=torch.channels_last))

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        return self.head(features)

    def classifier(self) -> nn.Linear:
        return self.head


class TimmBackbone(Backbone):
    """Any timm model by name, built with pretrained=False and ImageNet normalisation."""

    def __init__(self, name: str, num_outputs: int) -> None:
        super().__init__()
        try:
            import timm
        except ImportError as error:  # timm needs torchvision, which not every torch build has
            raise ConfigError(f"backbone timm:{name} needs timm (pip install 'reinead[timm]'): {error}") from error
        except RuntimeError as error:  # a torchvision built for another torch fails as timm imports it
            raise ConfigError(f"backbone timm:{name}: timm failed to import, its torchvision does not match "
                              f"torch {torch.__version__} (install the torchvision built for it): {error}") from error
        try:
            self.model = timm.create_model(name, pretrained=False, num_classes=num_outputs)
        except RuntimeError as error:
            raise ConfigError(f"timm cannot build {name!r}: {error}") from error
        self.num_features = self.model.num_features
        config = self.model.pretrained_cfg
        self.register_normalisation(config.get("mean", IMAGENET_MEAN), config.get("std", IMAGENET_STD))

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        features = self.model.forward_features(self.normalised(images))
        return self.model.forward_head(features, pre_logits=True)

    def load_pretrained(self, weights: str) -> None:
        """A timm state dict from a file (no name: nothing is downloaded); its classifier is dropped."""
        path = Path(weights)
        state = load_checkpoint(path, "pretrained weights")
        head = {f"{self.model.pretrained_cfg.get('classifier', 'fc')}.{part}" for part in ("weight", "bias")}
        load_state(self.model, {**{k: v for k, v in state.items() if k not in head},
                                **{k: v for k, v in self.model.state_dict().items() if k in head}},
                   path, "pretrained weights")

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        return self.model.get_classifier()(features)

    def classifier(self) -> nn.Linear:
        return self.model.get_classifier()


class EfficientNetBackbone(Backbone):
    """EfficientNet-Lite0 (`models.efficientnet`) with ImageNet normalisation and a head of the task's outputs."""

    def __init__(self, num_outputs: int) -> None:
        super().__init__()
        self.network = EfficientNetLite0(num_outputs)
        self.num_features = self.network.num_features
        self.register_normalisation(IMAGENET_MEAN, IMAGENET_STD)

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.network.features(self.normalised(images))

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        return self.network.classifier(features)

    def classifier(self) -> nn.Linear:
        return self.network.classifier

    def load_pretrained(self, weights: str) -> None:
        """"imagenet" (the extra's weights, `efficientnet.pretrained_weights`) or a file of the same
        network's weights under any names, loaded in order (`efficientnet.load_in_order`)."""
        path = pretrained_weights() if weights == "imagenet" else Path(weights)
        load_in_order(self.network, load_checkpoint(path, "pretrained weights"), skip_head=True)


class CosineClassifier(Backbone):
    """A backbone whose head scores the features by their cosine with each class's weight vector,
    times `scale`, the classifier ArcFace trains (Deng et al., CVPR 2019; the paper's face-recognition
    backbone is an IResNet-50 trained with it). Its logits divided by `scale` are cosines, which
    `train.backbone.angular_margin_loss` widens by the margin. The wrapped head's bias is unused.

    Args:
        backbone: the feature extractor and its linear head's weight (`classifier_weight`).
        scale: s, the logits' temperature (ArcFace's 64; 30 for the small world's 720 identities).
    """

    def __init__(self, backbone: Backbone, scale: float) -> None:
        super().__init__()
        self.backbone = backbone
        self.scale = scale
        self.num_features = backbone.num_features

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.backbone.forward_features(images)

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        weight = F.normalize(self.classifier_weight(), dim=-1)
        return self.scale * F.normalize(features, dim=-1) @ weight.T

    def classifier_weight(self) -> torch.Tensor:
        return self.backbone.classifier_weight()


BACKBONES: dict[str, Callable[[int], Backbone]] = {"small_cnn": SmallCNN, "efficientnet_lite0": EfficientNetBackbone}


def create_backbone(name: str, num_outputs: int, weights: str | Path | None = None,
                    input_size: int | None = None) -> Backbone:
    """Build a registered backbone (or `timm:NAME`) that sees images at `input_size` (None: as
    rendered), optionally loading a local state dict of the whole backbone (a trained one's)."""
    if name.startswith("timm:"):
        backbone = TimmBackbone(name.removeprefix("timm:"), num_outputs)
    elif name in BACKBONES:
        backbone = BACKBONES[name](num_outputs)
    else:
        raise ConfigError(f"unknown backbone {name!r}; choose from {', '.join(BACKBONES)} or timm:NAME")
    backbone.input_size = input_size
    if weights is not None:
        path = Path(weights)
        load_state(backbone, load_checkpoint(path, "backbone weights"), path, "backbone weights")
    return backbone


def freeze(backbone: Backbone) -> Backbone:
    """Evaluation mode and no gradients for the parameters: Rein-EAD keeps its backbone frozen."""
    backbone.eval()
    for parameter in backbone.parameters():
        parameter.requires_grad_(False)
    return backbone
