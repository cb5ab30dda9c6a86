"""`reinead render`: a contact sheet of a world, classes x views, with and without patch."""

from __future__ import annotations

import argparse
from pathlib import Path

from reinead.cli.options import world_arguments, world_config
from reinead.errors import ConfigError


def write_sheet(config, dynamics, out: Path, split: str = "test", instance: int = 0, seed: int = 0) -> Path:
    """The contact sheet of a world over a feasible region, as a PNG written atomically."""
    from reinead.io import write_atomically
    from reinead.world.contact_sheet import contact_sheet, sheet_states
    from reinead.world.world import World

    if out.suffix.lower() != ".png":
        raise ConfigError(f"the contact sheet is a PNG: give --out a .png path, got {out}")
    sheet = contact_sheet(World(config), sheet_states(dynamics.yaw_range, dynamics.pitch_range), split=split,
                          instance=instance, seed=seed)
    return write_atomically(out, lambda target: sheet.save(target, format="PNG"))


def _add_sheet_arguments(parser: argparse.ArgumentParser) -> None:
    world_arguments(parser)
    parser.add_argument("--split", default="test", help="train or test")
    parser.add_argument("--instance", type=int, default=0,
                        help="which instance of each class, from 0 (past its last: the last)")
    parser.add_argument("--yaw-range", type=float, nargs=2, default=(-35.0, 35.0), metavar=("MIN", "MAX"))
    parser.add_argument("--pitch-range", type=float, nargs=2, default=(0.0, 30.0), metavar=("MIN", "MAX"))


def command_render(args: argparse.Namespace) -> None:
    from reinead.world.dynamics import OrbitDynamics

    dynamics = OrbitDynamics(yaw_range=tuple(args.yaw_range), pitch_range=tuple(args.pitch_range))
    path = write_sheet(world_config(args), dynamics, Path(args.out), args.split, args.instance, args.seed)
    print(f"contact sheet written to {path}")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """The parser of `render`."""
    render = commands.add_parser("render", help="a contact sheet: classes x views, with and without patch")
    _add_sheet_arguments(render)
    render.add_argument("--out", required=True, help="PNG file to write")
    render.set_defaults(run=command_render)
