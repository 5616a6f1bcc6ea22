"""What train.py and evaluate.py run, from a composed config to ``metrics.json``: :func:`.train.train` and
:func:`.evaluate.evaluate`, each in its own module, so that scoring imports nothing of training (no Lightning).

The model kind (``model.kind``, see :mod:`selfmodel.model_kinds`) says how to build, check and score its model
and which downstream tasks follow; everything else (seeding, the datamodule, loggers, checkpoints, the run
folder) is shared (:mod:`.common`), built by :mod:`selfmodel.base.builders`, :mod:`selfmodel.training.checkpoints` and
:mod:`selfmodel.run.folder`.

Nothing silently wrong (docs/safety.md): the whole config is checked before any work
(:mod:`selfmodel.run.config_check`); a folder holding another config's results is refused, and the run's record is
written only once the run is built, so a failing run leaves a folder as it found it; training stops at the first
non-finite loss or parameter (:class:`selfmodel.training.callbacks.FiniteGuard`); a resumed run keeps its whole CSV
history and reports its total fit time (:mod:`selfmodel.training.history`); ``metrics.json`` is strict JSON.
"""
