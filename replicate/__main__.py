"""`python -m replicate`: the same command line as the `replicate` console script."""

import sys

from replicate.entry import main

sys.exit(main())
