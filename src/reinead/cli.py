"""The command line: `reinead demo | train | attack | evaluate | render | bench`.

Every command reports bad input in one line on stderr and exits with status 2, and writes
its files whole or not at all.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

from reinead.errors import ConfigError, ReineadError

DEMO_DIR = Path("reports/demo")


def _world_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="embedded",
                        help="'embedded' (procedural objects) or a mesh folder, one subfolder per class")
    parser.add_argument("--size", type=int, default=64, help="image height and width in pixels")
    parser.add_argument("--shape", default="rectangle", help="patch shape")
    parser.add_argument("--fraction", type=float, default=0.2, help="patch share of the front-view box")
    parser.add_argument("--supersample", type=int, default=1, help="samples per pixel side")
    parser.add_argument("--seed", type=int, default=0, help="seeds the objects and the patch texture")
    parser.add_argument("--shades", type=int, default=1,
                        help="split each embedded class by the hue of its body (1, 2, 3, 4 or 6)")
    parser.add_argument("--up-axis", help="the up axis of a mesh folder's files: +x, -x, +y, -y, +z or -z "
                        "(default: its reinead.yaml's, else +y; Z-up sets, robotics and CAD: +z)")
    parser.add_argument("--front-axis", help="the axis the front view sees (default: its reinead.yaml's, else -z, "
                        "or +x when the up axis is +z or -z; robotics sets: +x)")


def _world_config(args: argparse.Namespace):
    from reinead.world.render import RenderSettings
    from reinead.world.world import WorldConfig

    return WorldConfig(source=args.source, image_size=args.size, patch_shape=args.shape, patch_fraction=args.fraction,
                       seed=args.seed, shades=args.shades, render=RenderSettings(supersample=args.supersample),
                       up_axis=args.up_axis, front_axis=args.front_axis)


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
    _world_arguments(parser)
    parser.add_argument("--split", default="test", help="train or test")
    parser.add_argument("--instance", type=int, default=0,
                        help="which instance of each class, from 0 (past its last: the last)")
    parser.add_argument("--yaw-range", type=float, nargs=2, default=(-35.0, 35.0), metavar=("MIN", "MAX"))
    parser.add_argument("--pitch-range", type=float, nargs=2, default=(0.0, 30.0), metavar=("MIN", "MAX"))


def _task_arguments(parser: argparse.ArgumentParser) -> None:
    """--task and --device, which the commands that train or judge a run share."""
    parser.add_argument("--task", default="classification", choices=("classification", "verification", "detection"),
                        help="what the defender perceives (verification: the face-recognition protocol; "
                        "detection: the object's box in a room among distractors)")
    parser.add_argument("--device", default="cpu", help="where the networks run: cpu, cuda, cuda:1, ...")


def command_render(args: argparse.Namespace) -> None:
    from reinead.world.dynamics import OrbitDynamics

    dynamics = OrbitDynamics(yaw_range=tuple(args.yaw_range), pitch_range=tuple(args.pitch_range))
    path = write_sheet(_world_config(args), dynamics, Path(args.out), args.split, args.instance, args.seed)
    print(f"contact sheet written to {path}")


def command_demo(args: argparse.Namespace) -> None:
    from reinead.eval.demo import load_demo_config
    from reinead.eval.evaluation import run_evaluation

    start = time.perf_counter()
    folder = Path(args.out or (DEMO_DIR if args.task == "classification" else f"{DEMO_DIR}-{args.task}"))
    device = _device(args.device)
    config = load_demo_config(args.preset, Path(args.config) if args.config else None, args.set, args.task)
    check_output_folder(folder)
    write_sheet(config.run.world, config.run.dynamics, folder / "contact_sheet.png", seed=config.run.seed)
    outcome = run_evaluation(config, folder, args.resume, device, fresh=True)
    finish_report(folder, f"reinead demo --preset {args.preset} --task {args.task}")
    print()
    print(outcome["table"])
    for title, body in outcome["sections"].items():
        print(f"{title}\n\n{body}")
    files = ", ".join(sorted(path.name for path in folder.iterdir() if path.is_file() and path.suffix != ".jsonl"))
    print(f"demo: report written to {folder} ({files}) in {time.perf_counter() - start:.0f} s")


def finish_report(folder: Path, title: str) -> None:
    """The report's one page (`report.html`) and its pictures in TensorBoard (`tensorboard/report`)."""
    from reinead.eval.html import pictures, write_html_report
    from reinead.events import write_images

    write_html_report(folder, title)
    write_images(pictures(folder), folder / "tensorboard" / "report")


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


def _device(name: str) -> str:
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


def _join(device: str) -> tuple[str, Callable[[str], None]]:
    """Join a torchrun process group if there is one: this process's device, and its log
    (rank 0 speaks for the run, the others are silent)."""
    from reinead.distributed import device_for, init_from_environment

    main = init_from_environment(device).main
    return device_for(device), (print if main else lambda line: None)


def command_train(args: argparse.Namespace) -> None:
    from reinead.train.run_config import load_run_config
    from reinead.train.stages import train_stages

    folder = Path(args.out)
    config = load_run_config(args.preset, Path(args.config) if args.config else None, args.set, args.task)
    check_output_folder(folder)
    if (folder / "checkpoints").is_dir() and any((folder / "checkpoints").iterdir()) and not args.resume:
        raise ConfigError(f"{folder} already holds checkpoints: pass --resume to continue that run, "
                          "or choose another --out")
    device, log = _join(_device(args.device))
    start = time.perf_counter()
    trained = train_stages(config, folder, log=log, device=device)
    log(f"train: checkpoints in {folder / 'checkpoints'}, metrics in {folder / 'metrics.jsonl'} "
        f"({time.perf_counter() - start:.0f} s; backbone clean accuracy "
        f"{100 * trained.backbone_metrics['clean_test_accuracy']:.1f} %)")


def command_attack(args: argparse.Namespace) -> None:
    from reinead.attacks import ATTACKS, create_attack
    from reinead.attacks.presets import preset_parameters
    from reinead.config import parse_assignment
    from reinead.defenses.registry import DEMO_DEFENSES
    from reinead.eval.attack_report import attack_defense, write_attack_report
    from reinead.eval.demo import demo_defenses
    from reinead.eval.scenes import evaluation_scenes
    from reinead.train.stages import load_trained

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
    trained, config = load_trained(Path(args.run_folder), _device(args.device))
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


def command_evaluate(args: argparse.Namespace) -> None:
    from reinead.distributed import on_main
    from reinead.eval.evaluate_config import load_evaluate_config
    from reinead.eval.evaluation import run_evaluation

    other = args.task != "classification"
    folder = Path(args.out or ("reports/evaluate" + (f"-{args.task}" if other else "")))
    config = load_evaluate_config(args.preset, Path(args.config) if args.config else None, args.set, args.task)
    check_output_folder(folder)
    device, log = _join(_device(args.device))
    demo = Path(args.demo or (f"{DEMO_DIR}-{args.task}" if other else DEMO_DIR))
    outcome = run_evaluation(config, folder, args.resume, device, log, reuse=demo)
    on_main(lambda: finish_report(folder, f"reinead evaluate --preset {args.preset} --task {args.task}"))
    log("")
    log(outcome["table"])
    files = "results.json, results.md, report.html, accuracy_per_step.png"
    files += ", figures/" if config.kind == "benchmark" else ""
    log(f"evaluate: report written to {folder} ({files}) in {outcome['seconds']['total']:.0f} s")


def command_compare(args: argparse.Namespace) -> None:
    from reinead.eval.grid import ADAPTIVE_WORST
    from reinead.eval.paired import compare_defenders, compare_reports, load_attack_report

    if args.defenders is not None:
        if args.b is not None:
            raise ConfigError("compare --defenders takes one evaluation report, not two")
        comparison = compare_defenders(Path(args.a), *args.defenders, args.column or ADAPTIVE_WORST)
    elif args.column is not None:
        raise ConfigError("compare --column picks a column of an evaluation report: it needs --defenders A B")
    elif args.b is None:
        raise ConfigError("compare takes two attack reports, or one evaluation report with --defenders A B")
    else:
        comparison = compare_reports(load_attack_report(Path(args.a)), load_attack_report(Path(args.b)))
    print("\n".join(comparison.report()))
    if args.json:
        print(json.dumps(asdict(comparison)))


def command_bench(args: argparse.Namespace) -> None:
    from reinead.bench import run_benchmark

    figures = run_benchmark(args.what, batch=args.batch, size=args.size, runs=args.runs)
    print("\n".join(figures.report()))
    if args.json:
        print(json.dumps(asdict(figures)))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reinead", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="the main job: train Rein-EAD on the embedded world, attack, report")
    demo.add_argument("--config", help="YAML file of config sections on top of the preset")
    demo.add_argument("--out", help="report folder, checkpoints kept inside (default reports/demo, or "
                      "reports/demo-TASK for another task)")
    _task_arguments(demo)
    demo.add_argument("--preset", default="demo", help="demo, paper, full or tiny (the files of reinead/train/presets)")
    demo.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override a config field, e.g. --set online.iterations=50")
    demo.add_argument("--resume", action="store_true", help="finish the demo in --out where it stopped (same config)")
    demo.set_defaults(run=command_demo)

    train = commands.add_parser("train", help="train the backbone, OAPA bank and Rein-EAD defender")
    train.add_argument("--config", help="YAML file of config sections on top of the preset")
    train.add_argument("--preset", default="demo", help="demo, paper, full or tiny "
                       "(the files of reinead/train/presets)")
    train.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                       help="override a config field, e.g. --set online.iterations=50")
    train.add_argument("--out", default="runs/train", help="run folder: checkpoints/ and metrics.jsonl")
    _task_arguments(train)
    train.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    train.set_defaults(run=command_train)

    evaluate = commands.add_parser("evaluate", help="every defender against every attack: the paper's tables "
                                   "and figures")
    evaluate.add_argument("--preset", default="quick",
                          help="quick (25 minutes on 2 cores from nothing), standard, full, ablation (tables 2 and 4) "
                          "or tiny (the files of reinead/eval/presets)")
    evaluate.add_argument("--config", help="YAML file of EvaluateConfig sections on top of the preset")
    evaluate.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                          help="override a config field, e.g. --set seeds=5 or --set run.online.iterations=50")
    evaluate.add_argument("--out", help="report folder, its grid resumes there (default reports/evaluate, or "
                          "reports/evaluate-TASK for another task)")
    _task_arguments(evaluate)
    evaluate.add_argument("--resume", action="store_true", help="finish the evaluation in --out where it stopped")
    evaluate.add_argument("--demo", help="a demo run whose checkpoints to reuse when they match (default: the "
                          "task's demo folder)")
    evaluate.set_defaults(run=command_evaluate)

    render = commands.add_parser("render", help="a contact sheet: classes x views, with and without patch")
    _add_sheet_arguments(render)
    render.add_argument("--out", required=True, help="PNG file to write")
    render.set_defaults(run=command_render)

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
    compare.add_argument("a", help="a reinead attack report (its folder or results.json); with --defenders, "
                         "the folder of a reinead evaluate or demo report")
    compare.add_argument("b", nargs="?", help="another attack report on the same scenes")
    compare.add_argument("--defenders", nargs=2, metavar=("A", "B"), help="two defenders of one evaluation report")
    compare.add_argument("--column",
                         help="with --defenders: an attack of the report, adaptive_worst (default) or worst_case")
    compare.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    compare.set_defaults(run=command_compare)

    bench = commands.add_parser("bench", help="benchmarks that print figures")
    bench.add_argument("what", help="what to measure: render, defender, attacks, training, scale or memory")
    bench.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    bench.add_argument("--batch", type=int, default=64)
    bench.add_argument("--size", type=int, default=64)
    bench.add_argument("--runs", type=int, default=7)
    bench.set_defaults(run=command_bench)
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


if __name__ == "__main__":
    sys.exit(main())
