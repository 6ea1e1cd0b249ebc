"""The fused, compiled environment step (numba): the same step as the numpy reference path.

:mod:`.layout` packs a world and its state into the plain arrays the kernels read; the kernels
compute one copy each (:mod:`.filter`, :mod:`.advance`, :mod:`.observe`, summing in numpy's
order with :mod:`.sums`) and :mod:`.step` runs them over the batch in one compiled call. Like
``core`` and ``safety`` this package imports no RL stack (docs/model.md §10).
"""
