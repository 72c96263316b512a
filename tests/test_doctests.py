"""The examples in the docstrings of the pure modules run and give what they show (doctest)."""
from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import labrig.analysis.signals

PURE = ["labrig.rig", "labrig._json", "labrig.analysis.model.kinematics", "labrig.analysis.model.chain",
        "labrig.analysis.model.episodes", "labrig.live.impacts", "labrig.live.source",
        "labrig.demo", "labrig.progress", "labrig.reproduce", "labrig.acquisition_result", "labrig.drivers.simconfig"] + [
    m.name for m in pkgutil.iter_modules(labrig.analysis.signals.__path__, "labrig.analysis.signals.")]
#: modules whose public functions must carry at least one example
MUST_HAVE_EXAMPLES = ("labrig.rig", "labrig._json", "labrig.analysis.model.kinematics", "labrig.analysis.signals.strain",
                      "labrig.analysis.signals.torque")


@pytest.mark.parametrize("name", PURE)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed (run pytest --doctest-modules)"
    if name in MUST_HAVE_EXAMPLES:
        assert result.attempted > 0, f"{name} has no docstring examples"
