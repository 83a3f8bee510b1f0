"""Each tier runs the numpy it says it runs (the Makefile names it), and strict tiers really are strict."""

import os
import warnings

import numpy as np
import pytest


def test_numpy_is_the_version_under_test():
    expected = os.environ.get("ELD_EXPECT_NUMPY")
    if expected:  # "1." for the Blender 4.2-5.0 environments, "2." for the 5.3 and numpy 2 tiers
        assert np.__version__.startswith(expected), np.__version__


def test_a_deprecation_from_project_code_fails_the_strict_tiers():
    if not os.environ.get("ELD_STRICT_WARNINGS"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.warn("deprecated", DeprecationWarning, stacklevel=1)
        assert len(caught) == 1
        return
    with pytest.raises(DeprecationWarning):
        warnings.warn("deprecated", DeprecationWarning, stacklevel=1)  # attributed to tests.core.test_environment
