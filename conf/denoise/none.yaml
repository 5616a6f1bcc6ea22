# No filter.
_target_: selfmodel.denoise.base.Identity
