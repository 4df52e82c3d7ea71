"""`python -m safechem_core`: the same CLI as `safechem-shield`."""

import sys

from .cli import main

sys.exit(main())
