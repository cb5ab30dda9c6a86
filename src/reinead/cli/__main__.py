"""`python -m reinead.cli` runs the command line, as `python -m reinead` does."""

import sys

from reinead.cli import main

sys.exit(main())
