"""``python -m selfmodel.denoise.tune ...``: :func:`selfmodel.denoise.tune.command.main`."""

import sys

from selfmodel.denoise.tune.command import main

sys.exit(main())
