"""`reinead bench defender`: the latency of the defender's step against its backbone alone, on
untrained networks (speed does not depend on the weights)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.bench.timing import median_seconds


@dataclass(frozen=True)
class DefenderBenchmark:
    """Figures of `bench defender`: per-step latency of Rein-EAD against its backbone alone."""

    backbone_ms_batch1: float
    defender_ms_batch1: float
    latency_ratio_batch1: float
    backbone_ms_batch64: float
    defender_ms_batch64: float
    latency_ratio_batch64: float
    step_ms_by_t: list[float]
    prefix_ms_by_t: list[float]
    runs: int

    def report(self) -> list[str]:
        """What `reinead bench defender` prints."""
        lines = [f"defender benchmark: median of {self.runs} runs, untrained weights"]
        for batch in (1, 64):
            backbone, both = getattr(self, f"backbone_ms_batch{batch}"), getattr(self, f"defender_ms_batch{batch}")
            lines.append(f"  batch {batch:2d}: backbone {backbone:7.2f} ms, backbone + defender step {both:7.2f} ms, "
                         f"ratio {both / backbone:.2f}")
        return [*lines, "  step t with the cache (ms):   " + " ".join(f"{v:.2f}" for v in self.step_ms_by_t[::4]),
                "  prefix 0..t without it (ms):  " + " ".join(f"{v:.2f}" for v in self.prefix_ms_by_t[::4])]


def bench_defender(runs: int = 21, steps: int = 32, image_size: int = 64) -> DefenderBenchmark:
    """Latency of one step: backbone features, then the transformer step with its key/value cache
    and the heads, against the backbone alone (untrained weights: speed does not depend on them).
    Also the cost of step t with the cache against re-running the whole prefix without it."""
    from reinead.models.backbone import SmallCNN, freeze
    from reinead.models.defender import ActiveDefender, DefenderConfig
    from reinead.models.transformer import TransformerConfig

    backbone = freeze(SmallCNN(12))
    config = DefenderConfig(transformer=TransformerConfig(max_steps=steps))
    defender = ActiveDefender(backbone.num_features, 12, (10.0, 10.0), (-35.0, 0.0), (35.0, 30.0), config).eval()
    figures = {}
    with torch.no_grad():
        for batch in (1, 64):
            images = torch.rand(batch, 3, image_size, image_size)
            state, action = torch.zeros(batch, 2), torch.zeros(batch, 2)
            alone = median_seconds(lambda images=images: backbone.forward_features(images), runs)
            _, cache = defender.step(backbone.forward_features(images), state, action)

            def both(images=images, state=state, action=action, cache=cache):
                defender.step(backbone.forward_features(images), state, action, cache)

            full = median_seconds(both, runs)
            figures[batch] = (1000 * alone, 1000 * full, full / alone)
        features = torch.rand(64, steps, backbone.num_features)
        states, actions = torch.zeros(64, steps, 2), torch.zeros(64, steps, 2)
        step_ms, prefix_ms, cache = [], [], None
        for t in range(steps):
            timed_cache = cache
            step_ms.append(1000 * median_seconds(
                lambda t=t, c=timed_cache: defender.step(features[:, t], states[:, t], actions[:, t], c), 5))
            prefix_ms.append(1000 * median_seconds(
                lambda t=t: defender(features[:, :t + 1], states[:, :t + 1], actions[:, :t + 1]), 5))
            _, cache = defender.step(features[:, t], states[:, t], actions[:, t], cache)
    return DefenderBenchmark(*figures[1], *figures[64], step_ms, prefix_ms, runs)
