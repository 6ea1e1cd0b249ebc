"""The class-K functions live in one table (core/classk.py) that configs and kernels read."""

import numpy as np
import pytest

from splitcbf_env.config import ControllerConfig, ScenarioError
from splitcbf_env.core.classk import CLASS_K, kappa
from splitcbf_env.fused.scalars import kappa as _kappa


@pytest.mark.parametrize("code", range(len(CLASS_K)))
def test_every_entry_is_extended_class_k_and_the_kernel_agrees(code):
    r = np.linspace(-3.0, 3.0, 601)
    values = np.array([kappa(code, 2.0, float(v)) for v in r])
    assert kappa(code, 2.0, 0.0) == 0.0
    assert np.all(np.diff(values) > 0.0)  # strictly increasing through 0
    compiled = np.array([_kappa(code, 2.0, float(v)) for v in r])
    np.testing.assert_array_equal(compiled, values)


def test_hand_values():
    assert [kappa(c, 2.0, -1.5) for c in range(3)] == [-3.0, -4.5, -6.75]


def test_the_config_accepts_exactly_the_table():
    for name in CLASS_K:
        assert ControllerConfig(class_k=name).class_k == name
    with pytest.raises(ScenarioError, match=r"class_k must be one of \('linear', 'quadratic'"):
        ControllerConfig(class_k="square")
