"""`python -m planner.cli.main`: the `dnbv` command."""

import sys

from planner.cli.main import main

sys.exit(main())
