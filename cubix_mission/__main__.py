"""``python -m cubix_mission``: the ``cubix-mission`` command, for a checkout or an
environment whose scripts directory is not on PATH."""

import sys

from cubix_mission.launcher import main

sys.exit(main())
