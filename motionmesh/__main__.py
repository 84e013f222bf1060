"""``python -m motionmesh``: the command line (what ``motionmesh up`` starts its services with)."""

import sys

from motionmesh.cli import main

sys.exit(main())
