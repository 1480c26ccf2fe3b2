"""``python -m secest.cli``: the ``secest`` command."""

import sys

from . import main

sys.exit(main())
