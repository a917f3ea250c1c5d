"""``python -m facedyn``: the command line without a console script on PATH.

The Makefile and the README call the package this way (``.venv/bin/python -m facedyn``), so
no PATH set-up is needed.
"""

import sys

from facedyn.cli import main

sys.exit(main())
