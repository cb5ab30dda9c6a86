"""Break the code on purpose and check that the tests notice (mutation testing).

Each mutation is applied alone to a fresh copy of the repository (its tracked and untracked files,
without what git ignores, such as .venv), and the tests that must catch it run against that copy
(its `src` first on the import path). The same tests must pass on an unmutated copy
first (the control). The script prints one line per mutation and exits non-zero if any mutation
survives, that is if its tests still pass:

    .venv/bin/python tests/mutations.py            # the control and the seven mutations, about 8 minutes
    .venv/bin/python tests/mutations.py --list     # what they change

It is not collected by pytest (no test_ prefix): it runs the suite, it is not part of it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    """Replace `old` by `new` in `path` (exactly once each), then run `tests`."""

    name: str
    path: str
    edits: tuple[tuple[str, str], ...]
    tests: tuple[str, ...]


MUTATIONS = (
    Mutation("the shared ascent steps are no-ops (the patches never move)", "src/reinead/attacks/ascent.py",
             (("patches = torch.where(mask.bool(), stepped, patches)",
               "patches = torch.where(mask.bool(), patches, patches)"),
              ("        optimizer.step()\n", "        pass\n")),
             ("tests/test_attacks.py",)),
    Mutation("PPO's clipped surrogate with its sign flipped", "src/reinead/train/ppo.py",
             (("loss = -torch.min(unclipped, clipped).mean()", "loss = torch.min(unclipped, clipped).mean()"),),
             ("tests/test_policy_learning.py::test_ppo_learns_to_turn_where_the_class_shows",)),
    Mutation("resume does not restore the torch random generator", "src/reinead/train/checkpoint.py",
             (("    generator.set_state(state[\"generator\"][ranks().rank])\n", ""),),
             ("tests/test_policy_learning.py::test_a_phase_stopped_midway_resumes_to_the_uninterrupted_run",)),
    Mutation("the straight-through estimator passes no gradient through the removal mask",
             "src/reinead/defenses/base.py",
             (("return value.to(gradient_of).detach() + (gradient_of - gradient_of.detach())",
               "return value.to(gradient_of).detach() + 0 * (gradient_of - gradient_of.detach())"),),
             ("tests/test_baselines_segmentation.py::test_straight_through_gradient_is_the_chain_rule_with_a_soft_mask",)),
    Mutation("rollout feeds back the action as sampled, not as the camera turned", "src/reinead/rollout.py",
             (("previous = torch.as_tensor(applied, dtype=torch.float32)",
               "previous = action.detach().float()"),),
             ("tests/test_rollout.py",)),
    Mutation("a resumed run keeps the log lines of the iterations it repeats", "src/reinead/train/stages.py",
             (("    if not path.is_file():\n        return\n    done = {",
               "    if True:\n        return\n    done = {"),),
             ("tests/test_faults.py::test_a_killed_training_resumes_to_the_uninterrupted_run",)),
    Mutation("every scene reads the first scene's patch texture", "src/reinead/world/shade.py",
             (("which = torch.zeros_like(on_patch) if patch_of is None else scene[on_patch]",
               "which = torch.zeros_like(on_patch)"),),
             ("tests/test_render.py",)),
)


def fresh_copy(target: Path) -> Path:
    """The repository's tracked and untracked files (not ignored ones) copied into `target`."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.splitlines()
    for name in files:
        source = ROOT / name
        if source.is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / name)
    return target


def apply(mutation: Mutation, copy: Path) -> None:
    path = copy / mutation.path
    text = path.read_text()
    for old, new in mutation.edits:
        if text.count(old) != 1:
            raise SystemExit(f"mutation {mutation.name!r}: {old!r} is not in {mutation.path} exactly once")
        text = text.replace(old, new)
    path.write_text(text)


def survives(mutation: Mutation, mutate: bool = True) -> bool:
    """Whether the mutation's tests still pass on a fresh copy, mutated unless `mutate` is false."""
    with tempfile.TemporaryDirectory() as folder:
        copy = fresh_copy(Path(folder))
        if mutate:
            apply(mutation, copy)
        env = {**os.environ, "PYTHONPATH": str(copy / "src")}
        result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                                 *mutation.tests], cwd=copy, env=env, capture_output=True, text=True)
        return result.returncode == 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--list", action="store_true", help="print the mutations and exit")
    args = parser.parse_args()
    if args.list:
        for mutation in MUTATIONS:
            print(f"{mutation.name}: {mutation.path}; caught by {', '.join(mutation.tests)}")
        return 0
    for mutation in MUTATIONS:  # the control: on the unmutated copy the same tests pass
        if not survives(mutation, mutate=False):
            print(f"the tests of {mutation.name!r} fail on the unmutated copy: nothing is shown")
            return 2
    survivors = 0
    for mutation in MUTATIONS:
        alive = survives(mutation)
        survivors += alive
        print(f"{'SURVIVED' if alive else 'caught  '}  {mutation.name}")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
