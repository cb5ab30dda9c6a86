"""Two defenders on the same scenes, compared scene by scene (`reinead compare`): two attack
reports, or two defenders of one evaluation report under one of its columns.

Two defenders judged on the same held-out scenes differ by less than their intervals show: the
Wilson interval of each ASR counts every scene as independent, while most scenes fall the same way
under both. What tells them apart are the scenes broken under one only; under the hypothesis that
neither is more robust, each such scene is a fair coin's toss, so their split is judged by the
exact two-sided sign test (McNemar's exact test). It is how the README's claims that the learned
policy beats uniform actions "beyond chance" are checked. A stochastic defender of an evaluation is
judged on several seeds; a scene then counts for the side that is broken on fewer of them (a sign
test on the paired per-scene shares), which for one seed each is the test above.

One training run is one draw of what training makes. Given the reports of several training runs
(other training seeds, each judging both defenders on its held-out scenes, whose first views its
seed draws), the comparison pools them: A and B are paired within each run, each scene of each run
is a unit of the sign test, the ASRs are pooled counts, and each run's own ASRs and the spread of
B's lead across runs are reported beside, so a lead that one run alone carries shows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from reinead.attacks import ATTACKS
from reinead.errors import ConfigError
from reinead.eval.cells import CLEAN
from reinead.eval.evaluation import FRESH_CELLS
from reinead.eval.grid import Grid
from reinead.eval.intervals import wilson_interval
from reinead.eval.scoring import ADAPTIVE_WORST, WORST_CASE


def sign_test(only_a: int, only_b: int) -> float:
    """Two-sided exact p-value of a split of only_a + only_b discordant scenes, each side equally
    likely under the null: twice the binomial tail of the smaller side, at most 1."""
    count = only_a + only_b
    if count == 0:
        return 1.0
    tail = sum(math.comb(count, k) for k in range(min(only_a, only_b) + 1)) / 2**count
    return min(1.0, 2 * tail)


def load_attack_report(path: Path) -> dict:
    """The results.json of a `reinead attack` report (its folder or the file itself)."""
    file = path / "results.json" if path.is_dir() else path
    if not file.is_file():
        raise ConfigError(f"{path} holds no attack report (results.json of reinead attack)")
    try:
        report = json.loads(file.read_text())
    except json.JSONDecodeError as error:
        raise ConfigError(f"{file} is not JSON: {error}") from error
    if not isinstance(report, dict) or not isinstance(report.get("scenes"), list):
        raise ConfigError(f"{file} has no per-scene outcomes ('scenes'): is it a reinead attack report?")
    fields = ("scene", "clean_correct", "success")
    if not all(isinstance(scene, dict) and all(f in scene for f in fields) for scene in report["scenes"]):
        raise ConfigError(f"{file}: every scene needs {', '.join(fields)}")
    names = [scene["scene"] for scene in report["scenes"]]
    if len(set(names)) != len(names):
        raise ConfigError(f"{file} names a scene twice")
    return report


@dataclass(frozen=True)
class Side:
    """One report's figures: its name (attack against defense), ASR among its clean-correct
    scenes with the 95 % Wilson interval, and its counts (means over a stochastic defender's seeds)."""

    name: str
    asr: float
    interval: list[float]
    broken: float
    clean_correct: float


@dataclass(frozen=True)
class RunFigures:
    """One training run's ASRs of A and B in a pooled comparison (its report folder)."""

    report: str
    asr_a: float
    asr_b: float


@dataclass(frozen=True)
class PairedComparison:
    """Two reports on the same scenes: each one's ASR, the scenes broken under both and under each
    alone (broken: clean-correct and turned wrong; with seeds, equally often and more often), and
    the sign test's p-value on the latter."""

    scenes: int
    a: Side
    b: Side
    broken_both: int
    broken_a_only: int
    broken_b_only: int
    p_value: float
    runs: tuple[RunFigures, ...] = ()
    """Each training run's figures where several were pooled (empty for one report)."""

    def report(self) -> list[str]:
        """What `reinead compare` prints."""
        def side(label: str, s: Side) -> str:
            low, high = (100 * x for x in s.interval)
            return (f"  {label}: {s.name}: ASR {100 * s.asr:.1f} % [{low:.1f}, {high:.1f}] "
                    f"({s.broken:.4g} of {s.clean_correct:.4g} clean-correct)")

        units = f"{self.scenes} scenes" if not self.runs else \
            f"{self.scenes} scenes pooled over {len(self.runs)} training runs (each scene of each run a unit)"
        lines = [f"paired comparison on {units}", side("A", self.a), side("B", self.b),
                 f"  B minus A: {100 * (self.b.asr - self.a.asr):+.1f} points",
                 f"  broken under both {self.broken_both}, under A only {self.broken_a_only}, "
                 f"under B only {self.broken_b_only}: sign test p = {self.p_value:.3g} (two-sided)"]
        if self.runs:
            leads = torch.tensor([100 * (run.asr_b - run.asr_a) for run in self.runs])
            lines += [f"  run {run.report}: A {100 * run.asr_a:.1f} %, B {100 * run.asr_b:.1f} %" for run in self.runs]
            lines.append(f"  B minus A by run: {', '.join(f'{lead:+.1f}' for lead in leads.tolist())} points "
                         f"(mean {leads.mean():+.1f}, std {leads.std():.1f} across runs)")
        return lines


def _side(report: dict) -> Side:
    """A report's figures from its scenes' shares of judge draws right clean and broken (booleans
    for a defender judged once)."""
    scenes = report["scenes"]
    clean = sum(float(s["clean_correct"]) for s in scenes)
    broken = sum(float(s["success"]) for s in scenes)
    name = f"{report.get('attack', '?')} against {report.get('defense', '?')}"
    return Side(name, broken / clean if clean else 0.0, wilson_interval(broken, clean), broken, clean)


def compare_reports(a: dict, b: dict) -> PairedComparison:
    """Compare two attack reports (`load_attack_report`) that judged the same scenes, each scene by
    its share of judge draws broken under each."""
    broken = [{s["scene"]: float(s["success"]) for s in report["scenes"]} for report in (a, b)]
    if broken[0].keys() != broken[1].keys():
        missing = sorted(broken[0].keys() ^ broken[1].keys())
        raise ConfigError(f"the reports judged different scenes ({len(missing)} in one only, e.g. {missing[0]}): "
                          "a paired comparison needs the same scenes")
    shares = torch.tensor([(broken[0][name], broken[1][name]) for name in broken[0]], dtype=torch.float)
    return _paired(_side(a), _side(b), shares[:, 0], shares[:, 1])


def _paired(a: Side, b: Side, broken_a: torch.Tensor, broken_b: torch.Tensor) -> PairedComparison:
    """The comparison from each scene's share of seeds broken under A and under B."""
    only_a, only_b = int((broken_a > broken_b).sum()), int((broken_b > broken_a).sum())
    both = int(((broken_a == broken_b) & (broken_a > 0)).sum())
    return PairedComparison(len(broken_a), a, b, both, only_a, only_b, sign_test(only_a, only_b))


def load_evaluation(folder: Path) -> tuple[Grid, list[str]]:
    """The cells of a `reinead evaluate` or `reinead demo` report folder and the attacks it ran."""
    grids = [folder / "grid", folder / FRESH_CELLS / "grid"]
    cells = next((grid for grid in grids if any(grid.glob("cells*.jsonl"))), None)
    config = folder / "config.json"
    if cells is None or not config.is_file():
        raise ConfigError(f"{folder} holds no evaluation report (config.json and grid/cells*.jsonl of "
                          "reinead evaluate or demo)")
    run = json.loads(config.read_text())
    if run.get("run", {}).get("task") == "detection":
        raise ConfigError(f"{folder} is a detection report: its scenes are judged by AP, not one by one")
    grid = Grid(cells, log=lambda _: None)
    grid.load()
    return grid, list(run.get("attacks", {}))


def compare_defenders(folders: Path | Sequence[Path], a: str, b: str, column: str = ADAPTIVE_WORST
                      ) -> PairedComparison:
    """Two defenders of one evaluation report (`load_evaluation`) under one of its columns: an
    attack it ran, `adaptive_worst` (any adaptive attack) or `worst_case` (any attack); of several
    reports (training runs, each on as many held-out scenes), pooled over them."""
    folders = [folders] if isinstance(folders, Path) else list(folders)
    if len(folders) == 1:
        return _paired(*_run_shares(folders[0], a, b, column))
    shares = [_run_shares(folder, a, b, column) for folder in folders]
    sizes = {len(broken_a) for _, _, broken_a, _ in shares}
    if len(sizes) > 1:
        raise ConfigError(f"the reports judged different numbers of scenes ({', '.join(map(str, sorted(sizes)))}): "
                          "pooling training runs needs as many held-out scenes in each")

    def pooled(index: int) -> Side:
        broken, clean = sum(run[index].broken for run in shares), sum(run[index].clean_correct for run in shares)
        return Side(f"{shares[0][index].name} (pooled)", broken / clean if clean else 0.0,
                    wilson_interval(broken, clean), broken, clean)

    comparison = _paired(pooled(0), pooled(1), torch.cat([run[2] for run in shares]),
                         torch.cat([run[3] for run in shares]))
    runs = tuple(RunFigures(str(folder), run[0].asr, run[1].asr) for folder, run in zip(folders, shares, strict=True))
    return replace(comparison, runs=runs)


def _run_shares(folder: Path, a: str, b: str, column: str) -> tuple[Side, Side, torch.Tensor, torch.Tensor]:
    """One report's sides and each scene's share of seeds broken under A and under B."""
    grid, attacks = load_evaluation(folder)
    adaptive = [attack for attack in attacks if ATTACKS[attack].threat == "adaptive"]
    covered = {ADAPTIVE_WORST: adaptive, WORST_CASE: attacks}.get(column, [column] if column in attacks else [])
    if not covered:
        columns = ", ".join([*attacks, ADAPTIVE_WORST, WORST_CASE])
        raise ConfigError(f"{folder} has no column {column!r}: one of {columns}")
    judged = sorted({defense for defense, attack in grid.cells if attack == CLEAN})
    for name in (a, b):
        if name not in judged:
            raise ConfigError(f"{folder} judged no defender {name!r}: it judged {', '.join(judged)}")
        missing = [attack for attack in covered if (name, attack) not in grid.cells]
        if missing:
            raise ConfigError(f"{folder} has no cell of {name!r} under {', '.join(missing)} (an evaluation not "
                              "finished: --resume)")
    figures = grid.summary([a, b], covered)
    metric = column if len(covered) > 1 else covered[0]  # one attack: its own column
    broken = {name: grid.broken(name, covered) for name in (a, b)}  # seeds x scenes

    def side(name: str) -> Side:
        clean = torch.tensor(grid.cells[name, CLEAN].correct).sum(1).double().mean()
        return Side(f"{column} against {name}", figures[name].asr[metric], figures[name].intervals[metric],
                    float(broken[name].sum(1).double().mean()), float(clean))

    return side(a), side(b), broken[a].float().mean(0), broken[b].float().mean(0)
