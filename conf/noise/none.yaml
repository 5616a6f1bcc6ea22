# No corruption: the clean render (after the background).
_target_: selfmodel.corrupt.noise.NoCorruption
