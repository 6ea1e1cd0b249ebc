"""The kernels' tables (splitcbf_env/fused/tables.py): robot models and barrier kinds."""

import re

from splitcbf_env.config import DYNAMICS
from splitcbf_env.fused.barriers import BARRIERS
from splitcbf_env.fused.models import MODELS
from splitcbf_env.safety.problem import RowKind


def test_model_table_follows_the_scenario_names():
    """Consts.model[i] is robot i's index in config.DYNAMICS: the entry at that index, whose
    class is the name in CamelCase."""
    assert tuple(re.sub(r"(?<!^)([A-Z])", r"_\1", type(m).__name__).lower() for m in MODELS) == (
        DYNAMICS
    )
    assert [m.code for m in MODELS] == list(range(len(MODELS)))
    assert len({type(m) for m in MODELS}) == len(MODELS)  # one class each: compiled per entry


def test_barrier_table_covers_every_row_kind_once_at_its_level():
    assert sorted(k.code for k in BARRIERS) == sorted(int(k) for k in RowKind)
    for entry in BARRIERS:
        assert entry.level == RowKind(entry.code).level
    assert len({type(k) for k in BARRIERS}) == len(BARRIERS)
