"""``python -m gpbppo``: the ``gpbppo`` command line (``gpbppo.cli.main``)."""

import sys

from gpbppo.cli import main

sys.exit(main())
