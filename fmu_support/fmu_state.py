"""A block's FMU state as plain data, and its serialized form (``fmi2SerializeFMUstate``).

A block's state (:meth:`fmu_support.block.Block.get_state`) is plain data: numbers, lists,
dicts and tuples, copied so that the saved state stays valid however the block goes on.
:func:`capture` and :func:`restore` turn a model object of the project (a law, a buffer)
into such data and back. :func:`to_bytes` and :func:`from_bytes` serialize a state with a
header naming the FMU and the source hash of its build: a state is restored only into an
FMU built from the same sources.
"""
from __future__ import annotations

import contextlib
import copy
import json
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: the first field of every serialized state
STATE_FORMAT = "cable-cosim FMU state 1"
#: the build stamp under resources/ (written by master.builder), which holds the source hash
BUILD_STAMP = "cable_cosim_build.json"


def capture(obj: Any, skip: Sequence[str] = ()) -> dict[str, Any]:
    """The attributes of ``obj`` (instance dict or slots) as plain data, nested objects of the project included."""
    names = list(vars(obj)) if hasattr(obj, "__dict__") else list(type(obj).__slots__)
    out: dict[str, Any] = {}
    for n in names:
        if n in skip:
            continue
        v = getattr(obj, n)
        out[n] = ("object", capture(v)) if _is_project_object(v) else copy.deepcopy(v)
    return out


def restore(obj: Any, state: dict[str, Any]) -> None:
    """Set the attributes that :func:`capture` saved back onto ``obj`` (of the same structure)."""
    for n, v in state.items():
        if isinstance(v, tuple) and len(v) == 2 and v[0] == "object":
            restore(getattr(obj, n), v[1])
        else:
            setattr(obj, n, copy.deepcopy(v))


def _is_project_object(v: Any) -> bool:
    module = type(v).__module__.split(".")[0]
    return module not in ("builtins", "numpy") and (hasattr(v, "__dict__") or hasattr(type(v), "__slots__"))


def identity(model: str, resources: str | None) -> tuple[str, str]:
    """(model identifier, source hash of the build) that a serialized state of ``model`` must carry.

    ``resources``: the FMU's resources folder; without one, or without a readable build
    stamp there, the source hash is "".
    """
    source = ""
    if resources:
        with contextlib.suppress(OSError, ValueError, KeyError):
            stamp = json.loads((Path(resources) / BUILD_STAMP).read_text())
            source = str(stamp["source_hash"])
    return model, source


def to_bytes(ident: tuple[str, str], state: dict[str, Any]) -> bytes:
    """``state`` serialized with the header of ``ident`` (:func:`identity`)."""
    model, source = ident
    return pickle.dumps({"format": STATE_FORMAT, "model": model, "source": source, "state": state})


def from_bytes(ident: tuple[str, str], data: bytes) -> dict[str, Any]:
    """The state that :func:`to_bytes` serialized; ValueError unless its header is ``ident``'s."""
    model, source = ident
    try:
        saved = pickle.loads(data)
        header = (saved["format"], saved["model"], saved["source"])
    except Exception as exc:
        raise ValueError(f"not a serialized FMU state of cable-cosim ({type(exc).__name__}: {exc})") from None
    if header != (STATE_FORMAT, model, source):
        raise ValueError(f"the serialized state is of {header[1]} (format {header[0]!r}, source {header[2]!r}): "
                         f"expected a state of {model} (format {STATE_FORMAT!r}, source {source!r})")
    state: dict[str, Any] = saved["state"]
    return state
