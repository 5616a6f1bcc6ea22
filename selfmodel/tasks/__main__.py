"""``python -m selfmodel.tasks {trajectory|damage} ckpt_path=PATH [key=value ...]``; see selfmodel/tasks/run.py."""

import sys

from selfmodel.tasks.run import main

sys.exit(main())
