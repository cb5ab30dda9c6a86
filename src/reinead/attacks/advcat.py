"""AdvCaT, adversarial camouflage textures (Hu et al. 2023; the paper's appendix E.4).

Threat model: white box on the backbone, with an inconspicuous patch: a mosaic of polygons
(the Voronoi cells of P control points in the texture) each painted one of K base colours
taken from the scene itself (K-means, K = 4, over the pixels of its first view). The colour of
a cell is a Gumbel-softmax draw from its logits (the "latent seeds"), so it can be optimised
and ends as one of the K colours; the cells are soft (a softmax over the texel's distances to
the points) while optimising, so the control points get a gradient too, and hard at the end.
Adam on both (paper: lr 0.0005 for the points, 0.005 for the seeds, N = 200), maximising the
backbone's loss in expectation over M random feasible views per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import adam_ascent
from reinead.attacks.base import AttackTarget, register
from reinead.attacks.eot import ParametrisedEoT
from reinead.errors import check_positive


def kmeans(points: torch.Tensor, clusters: int, generator: torch.Generator, iterations: int = 10) -> torch.Tensor:
    """clusters x C centres of N x C points by Lloyd's iterations from distinct random points."""
    centres = points[torch.randperm(len(points), generator=generator)[:clusters]].clone()
    for _ in range(iterations):
        nearest = torch.cdist(points, centres).argmin(1)
        for k in range(len(centres)):
            members = points[nearest == k]
            if len(members):
                centres[k] = members.mean(0)
    return centres


def base_colours(target: AttackTarget, clusters: int) -> torch.Tensor:
    """B x K x 3 K-means colours of each scene's first view (the object and its surroundings)."""
    with torch.no_grad():
        images = target.defense.world.render(target.clean_scenes, target.initial_states).image
    return torch.stack([kmeans(image.flatten(1).T, clusters, target.generator) for image in images])


def mosaic(points: torch.Tensor, colours: torch.Tensor, size: int, sharpness: float | None) -> torch.Tensor:
    """B x 3 x size x size textures: texel t takes the colour (B x P x 3) of its Voronoi cell among
    the B x P x 2 points, softly (weights softmax(-sharpness * squared distance)) or, with None,
    of the nearest point."""
    axis = (torch.arange(size, dtype=torch.float32) + 0.5) / size
    texels = torch.stack(torch.meshgrid(axis, axis, indexing="xy"), -1).view(1, -1, 2)
    distance = torch.cdist(texels.expand(len(points), -1, -1), points) ** 2
    weights = (torch.nn.functional.one_hot(distance.argmin(-1), points.shape[1]).float() if sharpness is None
               else torch.softmax(-sharpness * distance, dim=-1))
    return (weights @ colours).transpose(1, 2).reshape(len(points), 3, size, size)


@register
@dataclass
class AdvCaT(ParametrisedEoT):
    """A camouflage mosaic of scene colours, its control points and colour seeds learnt by Adam."""

    name = "advcat"
    threat = "white_box"
    steps: int = 200
    samples: int = 10
    cells: int = 24
    colours: int = 4
    lr_points: float = 0.0005
    lr_seeds: float = 0.005
    temperature: float = 0.5
    sharpness: float = 400.0

    def __post_init__(self) -> None:
        check_positive(steps=self.steps, samples=self.samples, cells=self.cells, colours=self.colours,
                       lr_points=self.lr_points, lr_seeds=self.lr_seeds, temperature=self.temperature,
                       sharpness=self.sharpness)

    def optimise(self, target, patches):
        mask, size, batch = target.mask.bool(), patches.shape[-1], len(patches)
        palette = base_colours(target, self.colours)
        points = torch.rand(batch, self.cells, 2, generator=target.generator).requires_grad_(True)
        seeds = torch.zeros(batch, self.cells, palette.shape[1]).requires_grad_(True)

        def patch(soft: bool) -> torch.Tensor:
            if soft:
                uniform = torch.rand(seeds.shape, generator=target.generator).clamp(1e-6, 1 - 1e-6)
                choice = torch.softmax((seeds - torch.log(-torch.log(uniform))) / self.temperature, dim=-1)
            else:
                choice = torch.nn.functional.one_hot(seeds.argmax(-1), palette.shape[1]).float()
            texture = mosaic(points.clamp(0, 1), choice @ palette, size, self.sharpness if soft else None)
            return torch.where(mask, texture, patches)

        groups = [{"params": [points], "lr": self.lr_points}, {"params": [seeds], "lr": self.lr_seeds}]
        history = adam_ascent(lambda: self.objective(target, patch(soft=True)), groups, self.steps,
                              f"{self.name} steps")
        with torch.no_grad():
            final_patches = patch(soft=False)
        return self.finish(target, final_patches, history)
