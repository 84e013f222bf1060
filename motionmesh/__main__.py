"""``python -m motionmesh``: the command line (what ``motionmesh up`` starts its services with)."""

import sys

from motionmesh.app.cli import main

sys.exit(main())
