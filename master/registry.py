"""The controller registry: every controller the master can run, built in or from a plugin.

A controller is a :class:`controller_fmu.base.ControllerSpec` (its FMI-free law, parameter
preset, label and FMU wrapper). The built-in ones are the ``CONTROLLERS`` tuples of the
modules of :mod:`controller_fmu`; a package of another distribution registers its own
through the entry point group ``cable_cosim.controllers``, naming such a tuple, a module
that defines ``CONTROLLERS`` or one ControllerSpec::

    [project.entry-points."cable_cosim.controllers"]
    tdc = "cable_cosim_tdc.tdc:CONTROLLERS"

The build, the command line, the figures, compare, study and tune read this registry.
A plugin that cannot be loaded, or whose names clash with registered ones, is left out
with one line on stderr.
"""
from __future__ import annotations

import ast
import difflib
import functools
import importlib
import pkgutil
import re
import sys
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from types import MappingProxyType, ModuleType
from typing import Any

import controller_fmu
from controller_fmu.base import ControlLaw, ControllerSpec

from .errors import ConfigError

ENTRY_POINT_GROUP = "cable_cosim.controllers"
_NAME = re.compile(r"[a-z][a-z0-9_]*")


@functools.cache
def controllers() -> Mapping[str, ControllerSpec]:
    """Every registered controller by name, in table order (``order``, then name)."""
    found: dict[str, ControllerSpec] = {}
    for spec in _builtin():
        _check(spec, "controller_fmu")
        found[spec.name] = spec
    for ep in _entry_points():
        origin = f"plugin {ep.name} ({ep.value})"
        try:
            specs = _specs_of(ep.load())
            for spec in specs:
                _check(spec, origin)
        except Exception as exc:  # a broken plugin must not break the commands
            _warn(f"cable-cosim: controller {origin} is left out: {exc}")
            continue
        clash = [s.name for s in specs if s.name in found]
        if clash:
            _warn(f"cable-cosim: controller {origin} is left out: the name {clash[0]!r} is registered already")
            continue
        found.update((s.name, s) for s in specs)
    shared: dict[str, ControllerSpec] = {}
    for spec in found.values():
        other = shared.setdefault(spec.fmu, spec)
        if Path(other.wrapper) != Path(spec.wrapper):
            raise ConfigError(f"controllers {other.name} and {spec.name} share the FMU {spec.fmu} with different "
                              f"wrappers ({other.wrapper}, {spec.wrapper})")
    ordered = sorted(found.values(), key=lambda s: (s.order, s.name))
    return MappingProxyType({s.name: s for s in ordered})


def get_controller(name: str) -> ControllerSpec:
    """The controller registered as ``name``; ConfigError naming the choices (and the nearest one) otherwise."""
    registered = controllers()
    try:
        return registered[name]
    except (KeyError, TypeError):
        raise ConfigError(f"controller = {name!r} is not allowed: {choices_hint(str(name), registered)}") from None


def choices_hint(name: str, allowed: Iterable[str]) -> str:
    """``"did you mean X? choose one of A, B, C"`` for a name that is not among ``allowed``."""
    allowed = list(allowed)
    near = difflib.get_close_matches(name, allowed, n=1)
    return (f"did you mean {near[0]}? " if near else "") + f"choose one of {', '.join(allowed)}"


def _builtin() -> list[ControllerSpec]:
    """The ControllerSpecs of the modules of controller_fmu that define ``CONTROLLERS`` (found without importing
    the others)."""
    out: list[ControllerSpec] = []
    folder = Path(controller_fmu.__file__).parent
    for info in pkgutil.iter_modules([str(folder)]):
        source = folder / f"{info.name}.py"
        if source.is_file() and _defines_controllers(source.read_text()):
            out += _specs_of(importlib.import_module(f"controller_fmu.{info.name}"))
    return out


def _defines_controllers(source: str) -> bool:
    for node in ast.parse(source).body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) \
            else []
        if any(isinstance(t, ast.Name) and t.id == "CONTROLLERS" for t in targets):
            return True
    return False


def _entry_points() -> list[metadata.EntryPoint]:
    return sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)


def _specs_of(obj: Any) -> list[ControllerSpec]:
    if isinstance(obj, ModuleType):
        obj = getattr(obj, "CONTROLLERS", None)
    if isinstance(obj, ControllerSpec):
        return [obj]
    if isinstance(obj, (tuple, list)) and obj and all(isinstance(s, ControllerSpec) for s in obj):
        return list(obj)
    raise TypeError(f"expected a ControllerSpec or a tuple of them, got {type(obj).__name__}")


def _check(spec: ControllerSpec, origin: str) -> None:
    """Refuse a ControllerSpec that the master cannot run (TypeError naming the field)."""
    if not _NAME.fullmatch(spec.name):
        raise TypeError(f"{origin}: controller name {spec.name!r}: use lower-case letters, digits and '_'")
    if not (isinstance(spec.law, type) and issubclass(spec.law, ControlLaw)):
        raise TypeError(f"{origin}: controller {spec.name}: law must be a ControlLaw subclass")
    if not spec.law.OUTPUTS or spec.law.OUTPUTS[0][0] != "tau":
        raise TypeError(f"{origin}: controller {spec.name}: the law's first output must be the torque 'tau'")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", spec.fmu):
        raise TypeError(f"{origin}: controller {spec.name}: fmu {spec.fmu!r} must be a valid model identifier")
    if not Path(spec.wrapper).is_file():
        raise TypeError(f"{origin}: controller {spec.name}: its FMU wrapper {spec.wrapper} does not exist")
    params = spec.default_params()
    if not isinstance(params, spec.law.Params):
        raise TypeError(f"{origin}: controller {spec.name}: params must be a {spec.law.Params.__name__}")


def _warn(text: str) -> None:
    print(text, file=sys.stderr)
