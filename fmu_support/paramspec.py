"""Parameter sets as frozen dataclasses with per-field metadata.

Every parameter of the paper (section 4.1 and Table 1) is a field of a frozen
dataclass in the math packages. A field is either a scalar (``float`` or
``int``) or a per-joint pair (``tuple[float, float]``). Its *flat names* are the
names the FMUs and the command line use: ``m2`` for a scalar, ``K_p[1]`` and
``K_p[2]`` (1-based) for a pair.

This module is deliberately FMI-free: it only knows names, descriptions, units
and the allowed range of each value, so that the FMU wrappers, the master's
``--set`` handling and the tests all read one definition.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterator, Mapping
from typing import Any

#: bounds of the physical constants and initial values ("phys", "phys0", "bounded"): they keep
#: every product and quotient of the models' arithmetic finite and away from 0
PHYS_MIN, PHYS_MAX = 1e-6, 1e6
# Allowed ranges, by the short code used in field metadata.
_CHECKS = {
    "finite": (lambda v: True, "any finite value"),
    "pos": (lambda v: v > 0.0, "> 0"),
    "nonneg": (lambda v: v >= 0.0, ">= 0"),
    "open01": (lambda v: 0.0 < v < 1.0, "in the open interval (0, 1)"),
    "open12": (lambda v: 1.0 < v < 2.0, "in the open interval (1, 2)"),
    "gt1": (lambda v: v > 1.0, "> 1"),
    "phys": (lambda v: PHYS_MIN <= v <= PHYS_MAX, f"> 0, in [{PHYS_MIN:g}, {PHYS_MAX:g}]"),
    "phys0": (lambda v: 0.0 <= v <= PHYS_MAX, f">= 0, in [0, {PHYS_MAX:g}]"),
    "bounded": (lambda v: abs(v) <= PHYS_MAX, f"in [{-PHYS_MAX:g}, {PHYS_MAX:g}]"),
    "int_pos": (lambda v: v >= 1, "an integer >= 1"),
    "int01": (lambda v: v in (0, 1), "the integer 0 or 1"),
}


def param(default: Any, description: str, unit: str = "1", check: str = "finite") -> Any:
    """A dataclass field with the metadata the FMU wrappers and CLI need."""
    if check not in _CHECKS:
        raise KeyError(f"unknown check {check!r}")
    return dataclasses.field(
        default=default,
        metadata={"description": description, "unit": unit, "check": check},
    )


@dataclasses.dataclass(frozen=True)
class FlatParam:
    """One scalar parameter as an FMU or the command line sees it."""

    name: str  # flat name, e.g. "K_p[1]"
    field: str  # dataclass field, e.g. "K_p"
    index: int | None  # 0-based joint index for pairs, None for scalars
    value: float | int
    description: str
    unit: str
    check: str
    is_integer: bool

    @property
    def allowed(self) -> str:
        return _CHECKS[self.check][1]


class ParameterError(ValueError):
    """A parameter value outside its allowed range, with a message naming it."""


def check_value(owner: str, name: str, value: Any, check: str) -> None:
    """Raise ParameterError if ``value`` is not allowed for parameter ``name``."""
    ok, allowed = _CHECKS[check]
    if isinstance(value, bool):
        raise ParameterError(f"{owner} parameter {name} = {value!r} is not allowed: must be a number, {allowed}")
    if check in ("int_pos", "int01"):
        if not isinstance(value, int) or not ok(value):
            raise ParameterError(f"{owner} parameter {name} = {value!r} is not allowed: must be {allowed}")
        return
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{owner} parameter {name} = {value!r} is not allowed: must be a number, {allowed}") from None
    if not math.isfinite(v) or not ok(v):
        raise ParameterError(f"{owner} parameter {name} = {value!r} is not allowed: must be finite and {allowed}")


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def validate_fields(obj: Any, owner: str) -> None:
    """Check every field of a parameter dataclass against its metadata, and normalise it.

    A field whose default is a pair must be a sequence of two real numbers (it
    is stored as a tuple of floats); a scalar field must be one real number
    (stored as float, or int for the integer checks). Shape and type errors are
    reported like range errors: naming the parameter, its value and what is
    allowed.
    """
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        check = f.metadata["check"]
        is_pair = isinstance(f.default, tuple)
        if is_pair:
            if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or len(value) != 2:
                raise ParameterError(f"{owner} parameter {f.name} = {value!r} is not allowed: must have 2 elements "
                                     f"(one value per joint), each {_CHECKS[check][1]}")
            for i, v in enumerate(value):
                if not _is_real(v):
                    raise ParameterError(f"{owner} parameter {f.name}[{i + 1}] = {v!r} is not allowed: "
                                         f"must be a number, {_CHECKS[check][1]}")
                check_value(owner, f"{f.name}[{i + 1}]", v, check)
            object.__setattr__(obj, f.name, (float(value[0]), float(value[1])))
        else:
            if check in ("int_pos", "int01"):
                if not isinstance(value, numbers.Integral) or isinstance(value, bool):
                    raise ParameterError(f"{owner} parameter {f.name} = {value!r} is not allowed: "
                                         f"must be {_CHECKS[check][1]}")
                value = int(value)
            elif not _is_real(value):
                raise ParameterError(f"{owner} parameter {f.name} = {value!r} is not allowed: must be a number, "
                                     f"{_CHECKS[check][1]}")
            check_value(owner, f.name, value, check)
            object.__setattr__(obj, f.name, value if check in ("int_pos", "int01") else float(value))


def require(condition: bool, owner: str, message: str) -> None:
    """Raise a ParameterError for a cross-field condition that does not hold."""
    if not condition:
        raise ParameterError(f"{owner} parameters are not allowed: {message}")


def flatten(obj: Any) -> Iterator[FlatParam]:
    """The flat (FMI) view of a parameter dataclass, in field order."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        md = f.metadata
        if isinstance(value, tuple):
            for i, v in enumerate(value):
                yield FlatParam(f"{f.name}[{i + 1}]", f.name, i, float(v), md["description"] + f" (joint {i + 1})",
                                md["unit"], md["check"], False)
        else:
            is_int = md["check"] in ("int_pos", "int01")
            yield FlatParam(f.name, f.name, None, int(value) if is_int else float(value), md["description"],
                            md["unit"], md["check"], is_int)


def flat_dict(obj: Any) -> dict[str, float | int]:
    return {p.name: p.value for p in flatten(obj)}


def replace_flat(obj: Any, values: Mapping[str, Any], owner: str) -> Any:
    """A copy of ``obj`` with flat-named values replaced.

    A value is a number or its text (``--set``); it is typed by its parameter (an int for an integer
    parameter, else a float) and checked by the dataclass's own validation when the copy is made.
    Unknown names raise ParameterError listing the allowed names.
    """
    known = {p.name: p for p in flatten(obj)}
    changes: dict[str, Any] = {}
    for name, value in values.items():
        if name not in known:
            raise ParameterError(
                f"{owner} has no parameter named {name!r}; allowed names: {', '.join(known)}")
        p = known[name]
        value = typed(p, value, owner)
        if p.index is None:
            changes[p.field] = value
        else:
            current = list(changes.get(p.field, getattr(obj, p.field)))
            current[p.index] = value
            changes[p.field] = tuple(current)
    return dataclasses.replace(obj, **changes)


def typed(p: FlatParam, value: Any, owner: str) -> Any:
    """``value`` (a number or its text) as parameter ``p``'s type: int for an integer parameter, else float.

    A value of the wrong kind (a word, a fraction for an integer, a bool) is returned as it is, and the
    dataclass's validation refuses it; text that is no number raises ParameterError here.
    """
    if isinstance(value, str):
        text = value.strip()
        try:
            return int(text) if p.is_integer else float(text)
        except ValueError:
            kind = "an integer" if p.is_integer else "a number"
            raise ParameterError(f"{owner} parameter {p.name} = {value!r} is not allowed: must be {kind}, "
                                 f"{p.allowed}") from None
    if _is_real(value):
        if p.is_integer:
            return int(value) if float(value).is_integer() else value
        return float(value)
    return value
