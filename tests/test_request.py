"""``maglev.request``'s shared pieces: the number types refuse true/false as the kind of number they
are, and a request's copy checks what it is given as the request itself does."""

from __future__ import annotations

import math

import pytest

from maglev.calibrate.command import CalibrateRequest
from maglev.request import AtLeastOne, Count, DesignRequest, FieldError, PositiveNumber, RunRequest, checked_field
from maglev.sweep.plan import SweepRequest
from maglev.view import ViewRequest


@pytest.mark.parametrize(
    "annotation, value, says",
    [
        (AtLeastOne, True, "must be a whole number, not true/false"),
        (Count, False, "must be a whole number, not true/false"),
        (AtLeastOne, math.inf, "must be a finite whole number"),
        (PositiveNumber, True, "must be a number, not true/false"),
        (PositiveNumber, -math.inf, "must be a finite number"),
    ],
)
def test_a_number_field_refuses_true_false_and_infinity_naming_its_kind(annotation, value, says):
    """pydantic would take True as 1 (one draw, a rate of 1 Hz): refused, the words saying which
    kind of number the field wants."""
    with pytest.raises(FieldError) as error:
        checked_field(annotation, value, "n")
    assert str(error.value) == f"n={value!r}: {says}"


def test_the_number_fields_still_take_numbers_and_their_text():
    assert checked_field(AtLeastOne, "3", "n") == 3 and checked_field(Count, 0, "n") == 0
    assert checked_field(PositiveNumber, "2.5", "x") == 2.5 and checked_field(PositiveNumber, 1, "x") == 1.0


#: A good request, a bad update of one of its fields, and what its error says.
COPIES = [
    (RunRequest.of(scenario="servo"), {"against": "piv"}, "against='piv': must be a list of controllers"),
    (DesignRequest.of(), {"rate_hz": 300}, "rate_hz=300: must be 1000/n Hz"),
    (CalibrateRequest.of(recording="r.csv"), {"rate_hz": -5}, "rate_hz=-5: must be a finite number > 0 [Hz]"),
    (CalibrateRequest.of(recording="r.csv"), {"fixed": {"km": "abc"}}, "fixed['km']='abc': not a number"),
    (ViewRequest.of(scenario="servo"), {"live": "yes"}, "live='yes': must be true or false"),
    (SweepRequest.of(scenario="servo"), {"monte_carlo": 3}, "monte_carlo=3: needs at least one vary"),
    (SweepRequest.of(scenario="servo"), {"nothing": 1}, "nothing: no such option"),
]


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda **f: RunRequest.of(scenario="servo", **f), "force"),
        (lambda **f: RunRequest.of(scenario="servo", **f), "write"),
        (lambda **f: SweepRequest.of(scenario="servo", **f), "progress"),
        (lambda **f: CalibrateRequest.of(recording="r.csv", **f), "force"),
        (lambda **f: ViewRequest.of(scenario="servo", **f), "wait"),
    ],
)
@pytest.mark.parametrize("value", ["yes", 1, 0.0, None])
def test_every_requests_flags_take_only_true_or_false(make, field, value):
    """A flag of any command's request: pydantic's lax bool would read "yes", 1 or 0.0 as a
    choice the user never wrote (force="yes" overwriting a directory); each request refuses it
    alike, naming the field."""
    with pytest.raises(FieldError) as error:
        make(**{field: value})
    assert str(error.value) == f"{field}={value!r}: must be true or false"
    assert getattr(make(**{field: True}), field) is True


@pytest.mark.parametrize("request_, update, says", COPIES)
def test_a_copy_checks_its_update_as_the_request_does(request_, update, says):
    """``model_copy(update=...)``: pydantic's would take the values unchecked."""
    with pytest.raises(FieldError) as error:
        request_.model_copy(update=update)
    assert str(error.value).startswith(says), str(error.value)


def test_a_copy_with_good_values_is_the_request_made_with_them():
    given = CalibrateRequest.of(recording="r.csv", fit=["km"])
    copied = given.model_copy(update={"fixed": {"mass_kg": "0.0712"}, "rate_hz": "1000"})
    assert copied == CalibrateRequest.of(recording="r.csv", fit=["km"], fixed={"mass_kg": 0.0712}, rate_hz=1000.0)
    assert copied.fixed == {"mass_kg": 0.0712} and given.fixed == {}  # the original as it was
    deep = given.model_copy(deep=True)
    assert deep == given and deep.fit is not given.fit


@pytest.mark.parametrize(
    "value, says",
    [
        ("fast", "rate='fast': not a number [Hz]"),
        ("1e999", "rate='1e999': must be a finite number > 0 [Hz]"),  # text that overflows a float
        (10**400, "must be a finite number > 0 [Hz]"),  # a whole number beyond any float
        (0, "rate=0: must be a finite number > 0 [Hz]"),
        (True, "rate=True: must be a finite number > 0 [Hz]"),
        (None, "rate=None: must be a finite number > 0 [Hz]"),
    ],
)
def test_real_number_refuses_what_is_no_finite_positive_number(value, says):
    from maglev.request import real_number

    with pytest.raises(FieldError) as error:
        real_number(value, "rate", unit="Hz", positive=True)
    assert says in str(error.value)


def test_real_number_takes_numpy_scalars_and_text_as_the_float_they_are():
    import numpy as np

    from maglev.request import real_number

    taken = [real_number(v, "x") for v in (np.float32(2.5), np.int64(3), " 7e-5 ", -1)]
    assert taken == [2.5, 3.0, 7e-5, -1.0] and all(type(v) is float for v in taken)
