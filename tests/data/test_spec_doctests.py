"""The input spec's docstring examples run (``unstandardized``, ``with_channels``)."""

from __future__ import annotations

import doctest

import binpose.data.spec


def test_spec_examples_run():
    result = doctest.testmod(binpose.data.spec, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 4 and result.failed == 0
