"""`python -m wrapjax` runs the command-line interface."""

import sys

from wrapjax.cli import main

sys.exit(main())
