"""Behaviour unchanged: the tiny runs of a base commit and of the working tree give the same results.

A structural change (moving modules, splitting files) must not change a number. This script runs
the tiny demo of every task and the tiny evaluation twice, once from a copy of `--base` (its
committed files, `git archive`) and once from the working tree, each with its own `src` first on
the import path and the same seeds, then compares their `results.json` field by field. Timings
and memory (seconds, attack_seconds, inference_ms, training_seconds, training_peak_mib,
peak_memory_mb) differ from run to run and are left out. It prints the first differences and exits
non-zero when there are any:

    .venv/bin/python tests/golden.py --base HEAD~1      # about 7 minutes on 2 cores

The base's results are kept in the temporary folder under its commit's hash, so checking each
commit of a restructure against the same base runs the base once.

It is not collected by pytest (no test_ prefix): it runs two whole pipelines.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = {
    "demo": ["demo", "--preset", "tiny"],
    "demo-verification": ["demo", "--preset", "tiny", "--task", "verification"],
    "demo-detection": ["demo", "--preset", "tiny", "--task", "detection"],
    "evaluate": ["evaluate", "--preset", "tiny", "--demo", "demo"],
}
"""The runs compared, by the name of their output folder, as `reinead` arguments run in the folder
of the outputs (the evaluation reuses the tiny demo's stages, as a user's would)."""
TIMINGS = ("seconds", "attack_seconds", "inference_ms", "training_seconds", "training_peak_mib", "peak_memory_mb")


def run_all(source: Path, out: Path) -> dict[str, dict]:
    """Each run's results.json, made by the package under `source/src`."""
    env = {**os.environ, "PYTHONPATH": str(source / "src")}
    results = {}
    out.mkdir(parents=True)
    for name, arguments in RUNS.items():
        folder = out / name
        subprocess.run([sys.executable, "-m", "reinead", *arguments, "--out", name], cwd=out, env=env,
                       check=True, stdout=subprocess.DEVNULL)
        results[name] = json.loads((folder / "results.json").read_text())
    return results


def differences(base: object, new: object, where: str = "") -> list[str]:
    """Where `new` differs from `base`, timings aside."""
    if isinstance(base, dict) and isinstance(new, dict):
        found = [f"{where}.{key}: only in one" for key in sorted(set(base) ^ set(new))]
        for key in sorted(set(base) & set(new)):
            if key not in TIMINGS:
                found += differences(base[key], new[key], f"{where}.{key}")
        return found
    if isinstance(base, list) and isinstance(new, list) and len(base) == len(new):
        pairs = enumerate(zip(base, new, strict=True))
        return [line for index, (b, n) in pairs for line in differences(b, n, f"{where}[{index}]")]
    return [] if base == new else [f"{where}: {base!r} -> {new!r}"]


def base_results(commit: str) -> dict[str, dict]:
    """The runs' results at `commit`, made once and kept under the commit's hash."""
    sha = subprocess.run(["git", "rev-parse", commit], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    kept = Path(tempfile.gettempdir()) / f"reinead-golden-{sha}.json"
    if not kept.is_file():
        with tempfile.TemporaryDirectory() as scratch:
            base = Path(scratch) / "base"
            base.mkdir()
            archive = subprocess.run(["git", "archive", sha], cwd=ROOT, capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
            kept.write_text(json.dumps(run_all(base, Path(scratch) / "out")))
    return json.loads(kept.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="HEAD", help="the commit whose results the working tree must give")
    parser.add_argument("--most", type=int, default=20, help="how many differences to print")
    args = parser.parse_args()
    before = base_results(args.base)
    with tempfile.TemporaryDirectory() as scratch:
        after = run_all(ROOT, Path(scratch) / "out")
    found = [line for name in RUNS for line in differences(before[name], after[name], name)]
    for line in found[:args.most]:
        print(line)
    print(f"{len(found)} differences between {args.base} and the working tree over {', '.join(RUNS)}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
