# No filter.
_target_: selfmodel.denoise.Identity
