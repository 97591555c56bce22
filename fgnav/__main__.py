"""``python -m fgnav`` = the ``fgnav`` command."""

import sys

from .cli import main

sys.exit(main())
