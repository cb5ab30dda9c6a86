"""`reinead attack | compare | pool`: one registered attack on a trained run's defender, two reports
compared scene by scene with the paired sign test, and several training runs' tables side by side."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from reinead.cli.options import check_output_folder, checked_device
from reinead.errors import ConfigError


def command_attack(args: argparse.Namespace) -> None:
    from reinead.attacks import ATTACKS, create_attack
    from reinead.attacks.presets import preset_parameters
    from reinead.config import parse_assignment
    from reinead.defenses.registry import DEMO_DEFENSES
    from reinead.eval.attack_report import attack_defense, write_attack_report
    from reinead.eval.demo import demo_defenses
    from reinead.eval.scenes import evaluation_scenes
    from reinead.train.trained import load_trained

    if args.list:
        print("\n".join(sorted(ATTACKS)))
        return
    if not args.attack or not args.run_folder:
        raise ConfigError("give --attack NAME and --run RUN (or --list to see the attacks)")
    params = {**preset_parameters(args.preset, args.attack), **dict(map(parse_assignment, args.set))}
    create_attack(args.attack, **params)  # refuses bad names and parameters before any work
    if args.defense not in DEMO_DEFENSES:
        raise ConfigError(f"unknown defense {args.defense!r}; choose from {', '.join(DEMO_DEFENSES)}")
    folder = Path(args.out or f"reports/attack/{args.attack}-{args.defense}")
    check_output_folder(folder)
    trained, config = load_trained(Path(args.run_folder), checked_device(args.device))
    if config.task != "classification":
        raise ConfigError(f"reinead attack reports classification runs; {args.run_folder} is a {config.task} run: "
                          f"use reinead evaluate --task {config.task}")
    defense = demo_defenses(trained, config)[args.defense]
    data = evaluation_scenes(trained.world, config, args.limit, args.shape, args.fraction)
    report = attack_defense(defense, data, args.attack, params, config.seed)
    meta = {"checkpoint": args.run_folder, "preset": args.preset, "patch_shape": args.shape or config.world.patch_shape,
            "patch_fraction": args.fraction or config.world.patch_fraction}
    table = write_attack_report(folder, report, [scene.asset.name for scene in data.patched], meta)
    print(table, end="")
    print(f"attack: report written to {folder} (results.json, results.md, patches.pt, patches.png)")


def command_compare(args: argparse.Namespace) -> None:
    from reinead.eval.paired import compare_defenders, compare_reports, load_attack_report
    from reinead.eval.scoring import ADAPTIVE_WORST

    if args.defenders is not None:
        comparison = compare_defenders([Path(report) for report in args.reports], *args.defenders,
                                       args.column or ADAPTIVE_WORST)
    elif args.column is not None:
        raise ConfigError("compare --column picks a column of an evaluation report: it needs --defenders A B")
    elif len(args.reports) != 2:
        raise ConfigError("compare takes two attack reports, or evaluation reports with --defenders A B")
    else:
        comparison = compare_reports(*(load_attack_report(Path(report)) for report in args.reports))
    print("\n".join(comparison.report()))
    if args.json:
        print(json.dumps(asdict(comparison)))


def command_pool(args: argparse.Namespace) -> None:
    from reinead.eval.across_runs import across_runs
    from reinead.io import write_atomically

    table = across_runs([Path(report) for report in args.reports])
    if args.out:
        out = Path(args.out)
        check_output_folder(out.parent)
        write_atomically(out, lambda target: target.write_text(table))
    print(table, end="")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """The parsers of `attack`, `compare` and `pool`."""
    attack = commands.add_parser("attack", help="attack a trained defender with one registered attack")
    attack.add_argument("--list", action="store_true", help="print the registered attacks, one a line")
    attack.add_argument("--attack", help="registry name (see --list)")
    attack.add_argument("--run", "--defender", dest="run_folder", metavar="RUN",
                        help="the trained run to attack: its folder or its checkpoints/defender_online.pt "
                             "(--defender is the older name of this flag)")
    attack.add_argument("--defense", default="rein_ead",
                        help="the defender of the run to attack, one of defenses.registry.DEMO_DEFENSES "
                             "(an unknown name lists them)")
    attack.add_argument("--preset", default="paper", help="paper (the paper's settings) or quick")
    attack.add_argument("--set", action="append", default=[], metavar="PARAMETER=VALUE",
                        help="override an attack parameter, e.g. --set steps=50")
    attack.add_argument("--shape", help="patch shape (default: the run's)")
    attack.add_argument("--fraction", type=float, help="patch share of the front-view box (default: the run's)")
    attack.add_argument("--limit", type=int, help="attack N test scenes spread over the classes (default: all)")
    attack.add_argument("--out", help="report folder (default reports/attack/ATTACK-DEFENSE)")
    attack.add_argument("--device", default="cpu", help="where the networks run: cpu, cuda, cuda:1, ...")
    attack.set_defaults(run=command_attack)

    compare = commands.add_parser("compare", help="two attack reports on the same scenes, scene by scene, "
                                  "with the paired sign test")
    compare.add_argument("reports", nargs="+", metavar="REPORT",
                         help="two reinead attack reports on the same scenes (folders or results.json); with "
                         "--defenders, the folders of reinead evaluate or demo reports: one, or several training "
                         "runs on the same held-out scenes, pooled")
    compare.add_argument("--defenders", nargs=2, metavar=("A", "B"), help="two defenders of the evaluation reports")
    compare.add_argument("--column",
                         help="with --defenders: an attack of the report, adaptive_worst (default) or worst_case")
    compare.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    compare.set_defaults(run=command_compare)

    pool = commands.add_parser("pool", help="the tables of several training runs: each figure's mean, std and "
                               "range across runs")
    pool.add_argument("reports", nargs="+", metavar="REPORT", help="report folders of reinead evaluate or demo")
    pool.add_argument("--out", help="also write the table to this Markdown file")
    pool.set_defaults(run=command_pool)
