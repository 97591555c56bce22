"""``python -m fgnav`` = the ``fgnav`` command."""

import sys

from .cli import command

sys.exit(command())
