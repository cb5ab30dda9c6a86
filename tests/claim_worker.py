"""Run by `test_distributed.py` under torchrun: two rounds of claims over `count` items, the
rank that takes the first item of round one held up `hold` seconds by it; each rank's claims go
to OUT/claims-rank-R.json."""

import json
import sys
import time
from pathlib import Path

from reinead.distributed import claimed, init_from_environment, leave


def main(out: Path, count: int, hold: float) -> None:
    me = init_from_environment("cpu")
    rounds = []
    for round_ in range(2):
        taken = []
        for item in claimed(range(count)):
            taken.append(item)
            if round_ == 0 and item == 0:
                time.sleep(hold)
        rounds.append(taken)
    (out / f"claims-rank-{me.rank}.json").write_text(json.dumps(rounds))
    leave()


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]))
