"""`python -m reinead` runs the command line."""

import sys

from reinead.cli import main

sys.exit(main())
