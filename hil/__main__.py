"""``python -m hil`` runs the ``flexlink`` command line."""

import sys

from hil.cli import main

sys.exit(main())
