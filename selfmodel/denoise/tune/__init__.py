"""Task-aware tuning of the denoisers: the loss and its Adam loop (:mod:`.loss`), the command (:mod:`.command`,
``python -m selfmodel.denoise.tune``). Above the filters: they know only the file it writes
(:mod:`selfmodel.denoise.tuned_file`)."""
