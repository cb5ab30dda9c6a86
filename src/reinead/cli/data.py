"""`reinead data`: mesh folders built from archives that hold real textured objects."""

from __future__ import annotations

import argparse
from pathlib import Path


def command_zeroad(args: argparse.Namespace) -> None:
    from reinead.world.zeroad import CATEGORIES, build_mesh_set

    print(f"reading {args.deb} (its 3.3 GB of game assets are streamed out first, about 2 minutes)")
    counts = build_mesh_set(Path(args.deb), Path(args.out), args.per_category, args.texture_size)
    width = max(map(len, CATEGORIES))
    print("\n".join(f"  {name:{width}s} {count:4d}" for name, count in counts.items()))
    print(f"{sum(counts.values())} meshes in {len(counts)} categories written to {args.out} "
          f"(CC-BY-SA-3.0, Wildfire Games: see its LICENCE.txt); use it with --source {args.out}")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """The parsers of `data`."""
    data = commands.add_parser("data", help="build a mesh folder of real textured objects from an archive")
    sources = data.add_subparsers(dest="source", required=True)
    zeroad = sources.add_parser("0ad", help="0 A.D.'s game art, from Debian's 0ad-data package "
                                "(apt-get download 0ad-data)")
    zeroad.add_argument("--deb", required=True, help="the 0ad-data .deb file")
    zeroad.add_argument("--out", required=True, help="the mesh folder to write (must not exist)")
    zeroad.add_argument("--per-category", type=int, default=30, help="instances of each category at most")
    zeroad.add_argument("--texture-size", type=int, default=256, help="texels a side of each texture at most")
    zeroad.set_defaults(run=command_zeroad)
