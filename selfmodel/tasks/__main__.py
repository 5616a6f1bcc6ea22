"""``python -m selfmodel.tasks task=trajectory|damage ckpt_path=PATH [key=value ...]``; see tasks/command.py."""

import sys

from selfmodel.tasks.command import main

sys.exit(main())
