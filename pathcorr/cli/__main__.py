"""``python -m pathcorr.cli``: the ``pathcorr`` command line."""

import sys

from pathcorr.cli import main

sys.exit(main())
