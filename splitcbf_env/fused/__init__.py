"""The fused, compiled environment step (numba): the same step as the numpy reference path.

:mod:`.layout` packs a world and its state into the plain arrays the kernels read; the kernels
compute one copy each (``filter``, ``advance``, ``observe``) and :mod:`.step` runs them over the
batch in one compiled call.
"""
