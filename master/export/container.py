"""The loop as one container FMU (:func:`export_container`), built with fmu-manipulation-toolbox.

The container is an FMI 2.0 co-simulation FMU that steps its four embedded FMUs
(:mod:`master.export.loop`) in Jacobi order with the run's step; the signals of our CSV are its
outputs, ``plant_q_1`` for ``plant.q[1]`` (:func:`port_name`).
"""
from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..config import RunSpec
from ..errors import ConfigError
from .loop import COMPONENTS, LoopSpec, connections, recorded_signals, start_value_text


class ToolboxLog(logging.Handler):
    """Hands fmu-manipulation-toolbox's warnings and errors to ``log``, named as the toolbox's.

    Its "Loop of links through the embedded FMU 'X'" warnings are expected for this loop and are told
    once, with what they mean (:meth:`summary`).
    """

    LOOP = re.compile(r"Loop of links through the embedded FMU '([^']+)'")

    def __init__(self, log: Callable[[str], None] | None) -> None:
        super().__init__(logging.WARNING)
        self.log = log
        self.loops: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if (loop := self.LOOP.match(message)) is not None:
            self.loops.append(loop.group(1))
        elif self.log is not None:
            self.log(f"fmu-manipulation-toolbox: {message}")

    def summary(self) -> None:
        if self.loops and self.log is not None:
            self.log(f"fmu-manipulation-toolbox: the loops of links through {' and '.join(self.loops)} are cut for "
                     "the container's initialization, as expected: the feedback plant -> controller -> plant and "
                     "controller -> TdeDelay -> controller starts from the FMUs' start values, the initial exchange "
                     "of every Jacobi engine (the results match 'cable-cosim run --coupling jacobi')")


def port_name(component: str, variable: str) -> str:
    """Portable exposed name of a component's variable: plant, q[1] -> plant_q_1."""
    return f"{component}_{variable.replace('[', '_').replace(']', '')}"


def export_container(run: RunSpec, out: Path | str, fmu_dir: Path | str = "fmus",
                     log: Callable[[str], None] | None = None, mt: bool = False) -> Path:
    """Build a container FMU of ``run``'s loop with fmu-manipulation-toolbox; returns its path.

    The container steps its embedded FMUs in its parallel (Jacobi) mode with the run's
    step; the parameter values are the embedded FMUs' start values.
    """
    spec = LoopSpec(run, Path(fmu_dir))
    try:
        from fmu_manipulation_toolbox.assembly import AssemblyNode
    except ImportError:  # pragma: no cover - depends on the installation
        raise ConfigError("export-container needs fmu-manipulation-toolbox: pip install fmu-manipulation-toolbox") \
            from None
    out = Path(out).resolve()
    if out.suffix != ".fmu":
        raise ConfigError(f"--out {str(out)!r} is not allowed: a container FMU's file name must end in .fmu")
    identifier = out.stem
    if not (identifier.isidentifier() and identifier.isascii()):
        raise ConfigError(f"--out {str(out)!r} is not allowed: the file name (without .fmu) is the container's "
                          f"model identifier and must be letters, digits and underscores, not starting with a digit")
    fmu_paths = spec.build(log)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cable_cosim_container_") as tmp_name:
        tmp = Path(tmp_name)
        names = {}
        for comp in COMPONENTS:  # one embedded FMU file per component, named after it
            names[comp] = f"{comp}.fmu"
            shutil.copyfile(fmu_paths[comp], tmp / names[comp])
        node = AssemblyNode(f"{identifier}.fmu", step_size=run.step, mt=mt, auto_link=False, auto_input=False,
                            auto_output=False, auto_parameter=False)
        for comp in COMPONENTS:
            node.add_fmu(names[comp])
        for a, ac, b, bc in connections():
            node.add_link(names[a], ac, names[b], bc)
        for comp, var in recorded_signals(spec):
            node.add_output(names[comp], var, port_name(comp, var))
        for comp in COMPONENTS:
            for name, value in spec.parameters[comp].items():
                node.add_start_value(names[comp], name, start_value_text(value))
        fmt_logger = logging.getLogger("fmu_manipulation_toolbox")
        level, propagate = fmt_logger.level, fmt_logger.propagate
        handler = ToolboxLog(log)
        fmt_logger.addHandler(handler)
        fmt_logger.propagate = False  # its warnings reach ``log`` explained, not Python's bare last-resort handler
        if log is None:
            fmt_logger.setLevel(logging.ERROR)
        try:
            node.make_fmu(tmp)
        finally:
            fmt_logger.removeHandler(handler)
            fmt_logger.setLevel(level)
            fmt_logger.propagate = propagate
        handler.summary()
        built = tmp / f"{identifier}.fmu"
        tmp_dest = out.with_name(f".{out.name}.tmp{os.getpid()}")
        shutil.copyfile(built, tmp_dest)
        os.replace(tmp_dest, out)
    return out
