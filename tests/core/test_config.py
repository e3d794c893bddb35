"""Config dataclasses round-trip through argparse and JSON, and are validated."""

import argparse
import json
from dataclasses import dataclass
from typing import Literal

import pytest

from resdob.core import (
    InvalidInputError,
    add_config_arguments,
    config_from_args,
    config_from_dict,
    config_to_dict,
    option,
)


@dataclass(frozen=True)
class Inner:
    a: float = option(1.0, help="a gain, 1/s")

    def __post_init__(self) -> None:
        if self.a <= 0:
            raise InvalidInputError("Inner.a must be > 0")


@dataclass(frozen=True)
class Outer:
    steps: int = option(100, help="env steps")
    method: Literal["cbf", "res-dob-cbf"] = option("cbf", help="method preset")
    robust: bool = option(True, help="use the robust margin")
    gains: tuple[float, ...] = option((1.0, 2.0), help="per-channel gains")
    inner: Inner = option(factory=Inner, help="nested")
    tuned: Inner = option(factory=lambda: Inner(a=5.0), help="nested with a non-default factory")


def _parse(argv):
    p = argparse.ArgumentParser()
    add_config_arguments(p, Outer)
    return config_from_args(Outer, p.parse_args(argv))


def test_defaults_come_from_the_dataclass():
    assert _parse([]) == Outer()


def test_flags_override_and_nest():
    cfg = _parse(["--steps", "7", "--method", "res-dob-cbf", "--no-robust", "--gains", "3", "4", "5", "--inner-a", "2"])
    assert cfg == Outer(steps=7, method="res-dob-cbf", robust=False, gains=(3.0, 4.0, 5.0), inner=Inner(a=2.0))


def test_nested_config_starts_from_its_default_factory():
    assert _parse([]).tuned == Inner(a=5.0)
    assert _parse(["--tuned-a", "7"]).tuned == Inner(a=7.0)


def test_bad_choice_exits_2():
    with pytest.raises(SystemExit) as e:
        _parse(["--method", "nope"])
    assert e.value.code == 2


def test_validation_runs_on_parsed_values():
    with pytest.raises(InvalidInputError):
        _parse(["--inner-a", "-1"])


def test_json_round_trip_and_unknown_keys():
    cfg = Outer(steps=3, inner=Inner(a=0.5))
    data = json.loads(json.dumps(config_to_dict(cfg)))
    assert config_from_dict(Outer, data) == cfg
    with pytest.raises(InvalidInputError, match="unknown config keys"):
        config_from_dict(Outer, {**data, "stepz": 1})
