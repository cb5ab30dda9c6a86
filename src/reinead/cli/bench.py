"""`reinead bench`: the benchmarks that print figures (`reinead.bench`)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict


def command_bench(args: argparse.Namespace) -> None:
    from reinead.bench import run_benchmark

    figures = run_benchmark(args.what, batch=args.batch, size=args.size, runs=args.runs, source=args.source)
    print("\n".join(figures.report()))
    if args.json:
        print(json.dumps(asdict(figures)))


def add_commands(commands: argparse._SubParsersAction) -> None:
    """The parser of `bench`."""
    bench = commands.add_parser("bench", help="benchmarks that print figures")
    bench.add_argument("what", help="what to measure: render, defender, attacks, training, scale or memory")
    bench.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    bench.add_argument("--batch", type=int, default=64)
    bench.add_argument("--size", type=int, default=64)
    bench.add_argument("--runs", type=int, default=7)
    bench.add_argument("--source", default="embedded", help="the world bench render renders: embedded or a mesh folder")
    bench.set_defaults(run=command_bench)
