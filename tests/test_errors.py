"""The typed errors."""

from __future__ import annotations

import pickle

from alignpref.errors import InvalidInputError


def test_an_invalid_input_error_survives_pickling():
    """Sweep workers send their errors to the driver pickled; an unpicklable error broke the whole pool."""
    error = pickle.loads(pickle.dumps(InvalidInputError("feedback", "max regret is defined for choices")))
    assert isinstance(error, InvalidInputError)
    assert error.argument == "feedback"
    assert str(error) == "feedback: max regret is defined for choices"
