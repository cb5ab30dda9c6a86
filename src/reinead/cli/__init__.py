"""The command line: `reinead demo | train | attack | evaluate | render | bench | data`.

Every command reports bad input in one line on stderr and exits with status 2, and writes
its files whole or not at all.

One module per group of subcommands, each adding its parsers (`add_commands`): `runs` (demo,
train, evaluate), `render` (the contact sheet), `attack` (attack, compare), `bench` and `data`
(mesh folders built from archives); `options` holds the options and checks they share.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from reinead.cli import attack, bench, data, render, runs
from reinead.errors import ReineadError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reinead", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    runs.add_commands(commands)
    render.add_commands(commands)
    attack.add_commands(commands)
    bench.add_commands(commands)
    data.add_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from reinead.distributed import leave

    args = build_parser().parse_args(argv)
    status = 2
    try:
        args.run(args)
        status = 0
    except ReineadError as error:
        print(f"reinead {args.command}: error: {error}", file=sys.stderr)
    except OSError as error:  # the file system refused: say what and where, in one line
        where = f": {error.filename}" if error.filename else ""
        print(f"reinead {args.command}: error: {error.strerror or error}{where}", file=sys.stderr)
    finally:
        leave(finished=status == 0)
    return status
