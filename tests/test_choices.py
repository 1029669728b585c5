"""The shared check of a named option against its choices (``gpbppo.choices``)."""

import numpy as np
import pytest

from gpbppo.alignment.align import Expert, combine
from gpbppo.choices import check_choice
from gpbppo.experiments.reproduce import reproduce


def test_a_choice_is_returned_unchanged():
    assert check_choice("b", ("a", "b"), "letter") == "b"
    assert check_choice("x", {"x": 1, "y": 2}, "key") == "x"  # a mapping's keys


def test_a_bad_choice_names_the_option_the_choices_in_order_and_the_value():
    with pytest.raises(ValueError, match=r"^letter must be one of c, a, b, got 'z'$"):
        check_choice("z", ("c", "a", "b"), "letter")
    with pytest.raises(ValueError, match=r"^key must be one of y, x, got 3$"):
        check_choice(3, {"y": 0, "x": 1}, "key")


def test_combine_refuses_an_unknown_rule_before_using_the_front():
    experts = [Expert("a", np.array([0.5, 0.5]))]
    with pytest.raises(ValueError, match="rule must be one of mean, maxmin, got 'median'"):
        combine(experts, "median")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(experiment="exp9"), "experiment must be one of exp1, exp2, got 'exp9'"),
        (dict(experiment="exp1", budget="huge"), "budget must be one of"),
    ],
)
def test_reproduce_refuses_an_unknown_experiment_or_budget(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        reproduce(out=tmp_path / "out", **kwargs)
