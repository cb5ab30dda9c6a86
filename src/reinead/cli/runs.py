"""`reinead demo | train | evaluate`: train a run and judge it, each writing its folder.

The demo trains and evaluates in one folder; train writes a run's checkpoints and metrics;
evaluate judges every defender against every attack, reusing the demo's stages where they match.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from reinead.cli.options import check_output_folder, checked_device, task_arguments
from reinead.cli.render import write_sheet
from reinead.errors import ConfigError

DEMO_DIR = Path("reports/demo")


def command_demo(args: argparse.Namespace) -> None:
    from reinead.eval.demo import load_demo_config
    from reinead.pipeline.evaluate import run_evaluation

    start = time.perf_counter()
    folder = Path(args.out or (DEMO_DIR if args.task == "classification" else f"{DEMO_DIR}-{args.task}"))
    device = checked_device(args.device)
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


def join(device: str) -> tuple[str, Callable[[str], None]]:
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
    device, log = join(checked_device(args.device))
    start = time.perf_counter()
    trained = train_stages(config, folder, log=log, device=device)
    log(f"train: checkpoints in {folder / 'checkpoints'}, metrics in {folder / 'metrics.jsonl'} "
        f"({time.perf_counter() - start:.0f} s; backbone clean accuracy "
        f"{100 * trained.backbone_metrics['clean_test_accuracy']:.1f} %)")


def command_evaluate(args: argparse.Namespace) -> None:
    from reinead.distributed import on_main
    from reinead.eval.evaluate_config import load_evaluate_config
    from reinead.pipeline.evaluate import run_evaluation

    other = args.task != "classification"
    folder = Path(args.out or ("reports/evaluate" + (f"-{args.task}" if other else "")))
    config = load_evaluate_config(args.preset, Path(args.config) if args.config else None, args.set, args.task)
    check_output_folder(folder)
    device, log = join(checked_device(args.device))
    demo = Path(args.demo or (f"{DEMO_DIR}-{args.task}" if other else DEMO_DIR))
    outcome = run_evaluation(config, folder, args.resume, device, log, reuse=demo)
    on_main(lambda: finish_report(folder, f"reinead evaluate --preset {args.preset} --task {args.task}"))
    log("")
    log(outcome["table"])
    files = "results.json, results.md, report.html, accuracy_per_step.png"
    files += ", figures/" if config.kind == "benchmark" else ""
    log(f"evaluate: report written to {folder} ({files}) in {outcome['seconds']['total']:.0f} s")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """The parsers of `demo`, `train` and `evaluate`."""
    demo = commands.add_parser("demo", help="the main job: train Rein-EAD on the embedded world, attack, report")
    demo.add_argument("--config", help="YAML file of config sections on top of the preset")
    demo.add_argument("--out", help="report folder, checkpoints kept inside (default reports/demo, or "
                      "reports/demo-TASK for another task)")
    task_arguments(demo)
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
    task_arguments(train)
    train.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    train.set_defaults(run=command_train)

    evaluate = commands.add_parser("evaluate", help="every defender against every attack: the paper's tables "
                                   "and figures")
    evaluate.add_argument("--preset", default="quick",
                          help="quick (40 minutes on 2 cores from nothing), standard, full, ablation (tables 2 and 4) "
                          "or tiny (the files of reinead/eval/presets)")
    evaluate.add_argument("--config", help="YAML file of EvaluateConfig sections on top of the preset")
    evaluate.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                          help="override a config field, e.g. --set seeds=5 or --set run.online.iterations=50")
    evaluate.add_argument("--out", help="report folder, its grid resumes there (default reports/evaluate, or "
                          "reports/evaluate-TASK for another task)")
    task_arguments(evaluate)
    evaluate.add_argument("--resume", action="store_true", help="finish the evaluation in --out where it stopped")
    evaluate.add_argument("--demo", help="a demo run whose checkpoints to reuse when they match (default: the "
                          "task's demo folder)")
    evaluate.set_defaults(run=command_evaluate)
