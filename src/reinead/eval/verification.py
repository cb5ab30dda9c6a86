"""The verification evaluation: the face-recognition protocol on the world's held-out identities.

Every held-out scene is a probe; each identity is enrolled in a gallery from a view of its own,
drawn uniformly over the feasible region. A genuine pair is a probe and its own gallery entry; an
impostor pair is a probe and the gallery entry of another identity of the same class where
the world has one (the hard negatives of a fine-grained verification), else of the next
held-out identity. Each defender enrols the gallery and embeds the probes with its own
episodes, clean; its standard accuracy follows the LFW protocol on those pairs (`lfw_accuracy`,
10-fold) and its acceptance threshold is the best one on all of them (`best_threshold`).

The attacks then run in the two modes of the paper's table 1, each as a grid of its own:
dodging (the patch on probe A makes the genuine pair (A, A) rejected) and impersonation (the
patch on A makes the impostor pair (A, B) accepted). Both are the registry's untargeted
attacks on `Verification`'s pair targets, whose loss rises as a genuine pair drifts apart and
as an impostor pair closes in. An ASR is the share of the mode's pairs judged right clean
that the patch turns wrong; results carry the columns `impersonation_ATTACK` and
`dodging_ATTACK`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from reinead.defenses.base import Defense
from reinead.eval.grid import evaluate
from reinead.eval.report import markdown_table
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import DefenderResult
from reinead.tasks.verification import best_threshold, lfw_accuracy, pair_targets
from reinead.world.world import World

MODES = ("impersonation", "dodging")


def impostors(data: HeldOutScenes) -> np.ndarray:
    """For each probe, the held-out identity it is paired with as an impostor: the next scene of
    the same class (cyclically) where the class has another, else the next scene."""
    labels = data.labels.numpy()
    partners = np.empty(len(labels), dtype=int)
    for i, label in enumerate(labels):
        same = np.flatnonzero(labels == label)
        others = same[same != i]
        partners[i] = others[np.searchsorted(others, i) % len(others)] if len(others) else (i + 1) % len(labels)
    return partners


def enrol(defense: Defense, data: HeldOutScenes, gallery_states: np.ndarray, seed: int) -> tuple[torch.Tensor, ...]:
    """The defender's final embeddings of the clean gallery (from `gallery_states`) and of the
    clean probes (from the first views), on the CPU."""
    with torch.no_grad():
        gallery = defense.predict(data.clean, None, gallery_states, torch.Generator().manual_seed(seed))[-1]
        probes = defense.predict(data.clean, None, data.initial_states, torch.Generator().manual_seed(seed))[-1]
    return gallery.cpu(), probes.cpu()


def calibrate(defense: Defense, data: HeldOutScenes, gallery_states: np.ndarray, partners: np.ndarray,
              seed: int) -> dict:
    """The defender's LFW accuracy and threshold on the clean pairs, and its pair targets per mode."""
    gallery, probes = enrol(defense, data, gallery_states, seed)
    genuine = F.cosine_similarity(probes, gallery, dim=-1).numpy()
    impostor = F.cosine_similarity(probes, gallery[partners], dim=-1).numpy()
    similarities = np.concatenate([genuine, impostor])
    labels = np.concatenate([np.ones(len(genuine), bool), np.zeros(len(impostor), bool)])
    threshold, _ = best_threshold(similarities, labels)
    count = len(genuine)
    return {"accuracy": lfw_accuracy(similarities, labels, seed=seed), "threshold": threshold,
            "dodging": pair_targets(gallery, torch.ones(count, dtype=torch.bool), threshold),
            "impersonation": pair_targets(gallery[partners], torch.zeros(count, dtype=torch.bool), threshold),
            "genuine_similarity": float(genuine.mean()), "impostor_similarity": float(impostor.mean())}


def evaluate_verification(world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
                          seed: int = 0, log: Callable[[str], None] = print, seeds: int = 1,
                          folder: Path | None = None) -> tuple[dict[str, DefenderResult], dict[str, dict]]:
    """Every defender clean (LFW accuracy) and under every attack in both modes; returns the
    results (columns `MODE_ATTACK`) and each defender's calibration (accuracy, threshold, mean
    genuine and impostor similarity)."""
    gallery_states = defenses[0].dynamics.sample_states(np.random.default_rng(seed + 11), len(data.clean))
    partners = impostors(data)
    calibration = {d.name: calibrate(d, data, gallery_states, partners, seed) for d in defenses}
    for name, entry in calibration.items():
        log(f"  {name}: LFW accuracy {100 * entry['accuracy']:.1f} %, threshold {entry['threshold']:.3f}, "
            f"mean similarity genuine {entry['genuine_similarity']:.3f} / impostor {entry['impostor_similarity']:.3f}")
    results = {d.name: DefenderResult(calibration[d.name]["accuracy"], []) for d in defenses}
    per_step: dict[str, list] = {d.name: [] for d in defenses}
    for mode in MODES:
        pairs = replace(data, targets={name: entry[mode] for name, entry in calibration.items()})
        mode_folder = None if folder is None else folder / mode
        for name, result in evaluate(world, defenses, attacks, pairs, seed, log, seeds, mode_folder).items():
            per_step[name].append(result.clean_accuracy_per_step)
            for field in ("asr", "asr_std", "attacked_accuracy_per_step", "attack_objective", "attack_cost"):
                getattr(results[name], field).update({f"{mode}_{k}": v for k, v in getattr(result, field).items()})
            results[name].intervals.update({f"{mode}_{k}": v for k, v in result.intervals.items() if k in result.asr})
            results[name].scenes = result.scenes
    for name, rows in per_step.items():  # as many genuine as impostor pairs: the mean is over all pairs
        results[name].clean_accuracy_per_step = np.mean(rows, axis=0).tolist()
    summary = {name: {k: v for k, v in entry.items() if k not in MODES} for name, entry in calibration.items()}
    return results, summary


def verification_sections(results: dict[str, DefenderResult]) -> dict[str, str]:
    """The two halves of the paper's table 1 as report sections, one table per mode."""
    sections = {}
    for mode in MODES:
        prefix = f"{mode}_"
        halves = {name: replace(result, asr={k.removeprefix(prefix): v for k, v in result.asr.items()
                                             if k.startswith(prefix)},
                                asr_std={k.removeprefix(prefix): v for k, v in result.asr_std.items()
                                         if k.startswith(prefix)},
                                intervals={k.removeprefix(prefix): v for k, v in result.intervals.items()
                                           if k.startswith(prefix)})
                  for name, result in results.items()}
        sections[f"{mode.capitalize()} (ASR %, accuracy by the LFW protocol)"] = markdown_table(halves)
    return sections
