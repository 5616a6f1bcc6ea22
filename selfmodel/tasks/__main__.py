"""``python -m selfmodel.tasks task=trajectory|damage ckpt_path=PATH [key=value ...]``; see tasks/command.py."""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

from selfmodel.tasks.command import main  # noqa: E402

sys.exit(main())
