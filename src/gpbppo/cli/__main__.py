import sys

from gpbppo.cli import main

sys.exit(main())
