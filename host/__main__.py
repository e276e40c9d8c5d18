"""``python -m lsdflow`` is the ``lsdflow`` command."""
import sys

from .cli import main

sys.exit(main())
