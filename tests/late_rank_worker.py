"""Run by `test_distributed.py` under torchrun: rank 1 reaches a gather `late` seconds after
rank 0, in a process group joined as the commands join it (or with the `timeout` given)."""

import sys
import time
from datetime import timedelta

from reinead.distributed import GROUP_TIMEOUT, gather, init_from_environment, leave


def main(late: float, timeout: float | None) -> None:
    me = init_from_environment("cpu", GROUP_TIMEOUT if timeout is None else timedelta(seconds=timeout))
    if me.rank == 1:
        time.sleep(late)
    assert gather([me.rank]) == [0, 1]
    leave()


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]) if len(sys.argv) > 2 else None)
