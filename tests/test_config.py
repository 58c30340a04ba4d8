"""Configuration: defaults are one valid scenario; bad values name the field and the bound."""

from __future__ import annotations

import re

import pytest
from messages import assert_says
from pydantic import ValidationError

from app.config import (
    BoxConfig,
    ControlConfig,
    FieldConfig,
    LearnConfig,
    MasterConfig,
    Scenario,
    SlaveConfig,
    format_validation_error,
)


def _message(excinfo: pytest.ExceptionInfo) -> str:
    return format_validation_error(excinfo.value)


def test_defaults_are_a_valid_calibrated_scenario():
    s = Scenario()
    assert s.control.dt == pytest.approx(1e-3)
    assert s.n_demonstrations == 5
    assert max(s.field.table_size) <= 0.5  # a workspace of ~0.3 m
    # round-trips through JSON
    assert Scenario.model_validate_json(s.model_dump_json()) == s


def test_negative_mass_names_the_field_and_the_bound():
    with pytest.raises(ValidationError) as e:
        SlaveConfig(mass=-1.0)
    msg = _message(e)
    assert msg.startswith("mass:")
    assert "greater than 0" in msg and "-1.0" in msg


def test_negative_link_mass_of_the_master():
    with pytest.raises(ValidationError) as e:
        MasterConfig(link_masses=(1.0, -0.5))
    assert_says(_message(e), re.compile(r"^link_masses\.1: "), "greater than 0", "(got -0.5)")


def test_k_below_one():
    with pytest.raises(ValidationError) as e:
        LearnConfig(n_components=0)
    msg = _message(e)
    assert msg.startswith("n_components:") and "greater than or equal to 1" in msg


def test_box_off_the_table():
    with pytest.raises(ValidationError) as e:
        FieldConfig(box_b=BoxConfig(center=(0.2, 0.0), half_size=0.02))
    msg = _message(e)
    assert "box_b" in msg and "off the table" in msg


def test_rate_of_zero():
    with pytest.raises(ValidationError) as e:
        ControlConfig(rate_hz=0)
    msg = _message(e)
    assert msg.startswith("rate_hz:") and "greater than or equal to 250" in msg


def test_nan_is_refused():
    with pytest.raises(ValidationError) as e:
        SlaveConfig(friction=float("nan"))
    assert "friction" in _message(e)


def test_nested_path_is_reported():
    with pytest.raises(ValidationError) as e:
        Scenario.model_validate({"slave": {"mass": 0}})
    assert _message(e).startswith("slave.mass:")


def test_unknown_field_is_refused():
    with pytest.raises(ValidationError) as e:
        Scenario.model_validate({"slave": {"mas": 1.0}})
    assert "slave.mas" in _message(e)


def test_unreachable_box_for_the_master():
    with pytest.raises(ValidationError) as e:
        Scenario(master=MasterConfig(base=(0.0, -2.0)))
    assert "out of the master's reach" in _message(e)


def test_overlapping_boxes():
    with pytest.raises(ValidationError) as e:
        FieldConfig(box_b=BoxConfig(center=(-0.09, -0.07), half_size=0.02))
    assert "overlap" in _message(e)


def test_regularisation_below_ten_micrometres_is_refused():
    with pytest.raises(ValidationError) as e:
        LearnConfig(reg_position=1e-9)
    assert_says(
        _message(e), re.compile(r"^reg_position: "), "greater than or equal to 0.00001", "1e-09"
    )
