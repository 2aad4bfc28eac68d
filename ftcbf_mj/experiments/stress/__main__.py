"""``python -m ftcbf_mj.experiments.stress``: run a batch of stress seeds (see :func:`ftcbf_mj.cli.stress_main`)."""

import sys

from ...cli import stress_main

sys.exit(stress_main())
