"""`python -m replicate`: the same command line as the `replicate` console script."""

import sys

from replicate.cli import main

sys.exit(main())
