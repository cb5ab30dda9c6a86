"""What the subcommands share: the world's and the task's options, and the checks of the device
and the output folder made before any work."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from reinead.errors import ConfigError


def world_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the world a command renders (`world_config` reads them)."""
    parser.add_argument("--source", default="embedded",
                        help="'embedded' (procedural objects) or a mesh folder, one subfolder per class")
    parser.add_argument("--size", type=int, default=64, help="image height and width in pixels")
    parser.add_argument("--shape", default="rectangle", help="patch shape")
    parser.add_argument("--fraction", type=float, help="patch share of the front-view box (default: the world's, 0.2)")
    parser.add_argument("--supersample", type=int, default=1, help="samples per pixel side")
    parser.add_argument("--seed", type=int, default=0, help="seeds the objects and the patch texture")
    parser.add_argument("--shades", type=int, default=1,
                        help="split each embedded class by the hue of its body (1, 2, 3, 4 or 6)")
    parser.add_argument("--up-axis", help="the up axis of a mesh folder's files: +x, -x, +y, -y, +z or -z "
                        "(default: its reinead.yaml's, else +y; Z-up sets, robotics and CAD: +z)")
    parser.add_argument("--front-axis", help="the axis the front view sees (default: its reinead.yaml's, else -z, "
                        "or +x when the up axis is +z or -z; robotics sets: +x)")


def world_config(args: argparse.Namespace):
    """The `WorldConfig` of the options `world_arguments` added."""
    from reinead.world.fragments import RenderSettings
    from reinead.world.world import WorldConfig

    fraction = {} if args.fraction is None else {"patch_fraction": args.fraction}
    return WorldConfig(source=args.source, image_size=args.size, patch_shape=args.shape, seed=args.seed,
                       shades=args.shades, render=RenderSettings(supersample=args.supersample),
                       up_axis=args.up_axis, front_axis=args.front_axis, **fraction)


def task_arguments(parser: argparse.ArgumentParser) -> None:
    """--task and --device, which the commands that train or judge a run share."""
    parser.add_argument("--task", default="classification", choices=("classification", "verification", "detection"),
                        help="what the defender perceives (verification: the face-recognition protocol; "
                        "detection: the object's box in a room among distractors)")
    parser.add_argument("--device", default="cpu", help="where the networks run: cpu, cuda, cuda:1, ...")


def check_output_folder(folder: Path) -> None:
    """Refuse, before any work, an output folder that cannot be one: an existing file, a path
    under a file, or a place this user may not write."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file, not a folder")
    existing = next(parent for parent in (folder, *folder.parents) if parent.exists())
    if not existing.is_dir():
        raise ConfigError(f"--out {folder} lies under {existing}, which is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {folder}: {existing} is not writable")


def checked_device(name: str) -> str:
    """The device `name`, refused in one line where this machine has none such."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise ConfigError(f"unknown device {name!r}: {error}") from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} asked for, but this torch build sees no CUDA device")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"device {name!r} asked for, but this machine has {torch.cuda.device_count()} CUDA devices")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device {name!r} is not supported: give cpu, cuda or cuda:N")
    return name
