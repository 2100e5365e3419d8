"""A thin layer over fmpy's FMU2Slave for a fixed-step co-simulation loop.

fmpy's ``getReal``/``setReal`` allocate ctypes arrays on every call. Here each
exchange is a :class:`RealPort`, bound once to preallocated value-reference and
value arrays, that calls the FMI C functions fmpy loaded and checks the status.
The FMU's log messages are collected so that an error carries the FMU's own
explanation.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2True, fmi2ValueReference

from .cache import cache_dir

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


def hard_exit(code: int) -> NoReturn:
    """End the process after Python's own clean-up but before the C-level exit handlers.

    PythonFMU 0.7.0's binaries release their interpreter state twice at exit
    (a C++ static destructor, then a library destructor), which makes glibc
    abort now and then ("corrupted double-linked list", exit status 134) in
    any process that loaded one of its FMUs. The libraries cannot be unloaded
    earlier (they hold STB_GNU_UNIQUE symbols), so processes that ran FMUs end
    here: atexit functions run, streams are flushed, then ``os._exit``.
    """
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
        os._exit(int(code))


def unpacked(fmu: Path | str) -> str:
    """The folder of the FMU unpacked, keyed by the sha256 of its bytes; unpacked on first use.

    An FMU is unpacked into ``.tmp-<pid>-*`` and renamed into place, so
    concurrent processes never see half a folder; such temporary folders of
    processes that no longer run are removed here.
    """
    digest = hashlib.sha256(Path(fmu).read_bytes()).hexdigest()
    root = cache_dir("fmu")
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob(".tmp-*-*"):
        pid = stale.name.split("-")[1]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    target = root / digest
    if target.is_dir():
        return str(target)
    tmp = tempfile.mkdtemp(prefix=f".tmp-{os.getpid()}-", dir=root)
    try:
        extract(str(fmu), unzipdir=tmp)
        os.rename(tmp, target)
    except OSError:
        if not target.is_dir():  # else another process unpacked the same FMU first
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return str(target)


def pid_alive(pid: int) -> bool:
    """Whether a process with this id runs (a zombie counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class FmuError(RuntimeError):
    """An FMI call returned Error/Fatal/Discard.

    The message is one line: the call, its status and the first line of the FMU's last error
    message (``reason``); ``log`` holds the FMU's last messages in full (tracebacks included).
    """

    def __init__(self, message: str, reason: str = "", log: str = "") -> None:
        super().__init__(message)
        self.reason = reason
        self.log = log


class FmuBase:
    """What an FMU instance of either FMI version has: its model description, its unpacked folder, its log, errors.

    :class:`FmuInstance` (FMI 2.0) and :class:`master.fmi3.FmuInstance3` (FMI 3.0) derive from it and
    set the instance and the getter and setter of its floating-point variables, which :class:`RealPort` calls;
    closing is the same for both.
    """

    fmu: Any  # fmpy's FMU2Slave or FMU3Slave
    _alive: bool
    _component: Any
    _get_real: Any
    _set_real: Any

    def __init__(self, path: Path | str, instance_name: str) -> None:
        self.path = Path(path)
        self.name = instance_name
        self.md = read_model_description(str(self.path), validate=False)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self._unzip = unpacked(self.path)
        self.messages: list[str] = []

    def log(self, status: int, category: bytes | None, message: bytes | None) -> None:
        """Keep one of the FMU's log messages."""
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        self.messages.append(f"[{STATUS.get(status, status)}] {cat}: {text}")

    # ---------------------------------------------------------------- errors
    def _fail(self, what: str, status: int) -> None:
        errors = [m for m in self.messages if m.startswith(("[Error]", "[Fatal]"))]
        # "[Error] logStatusError: plant: do_step raised ...": the text after the category, first line only
        reason = errors[-1].split(": ", 1)[-1].splitlines()[0] if errors else "the FMU logged no error"
        raise FmuError(f"{self.name}: {what} returned {STATUS.get(status, status)}: {reason}", reason,
                       "\n".join(self.messages[-6:]))

    def call(self, what: str, fn: Callable[..., int], *args: Any) -> None:
        """Call an fmpy method, turning its exception into FmuError with the log."""
        try:
            fn(*args)
        except Exception as exc:
            status = getattr(exc, "status", 3)
            self._fail(f"{what} ({exc})", status)

    def vr(self, name: str) -> int:
        try:
            return int(self.variables[name].valueReference)
        except KeyError:
            raise KeyError(f"{self.name} ({self.path.name}) has no variable {name!r}") from None

    # ------------------------------------------- what the couplings call (each version's)
    def initialize(self, start_time: float, stop_time: float | None, start_values: dict) -> None:
        """Initialize at ``start_time`` with the parameter values ``start_values``."""
        raise NotImplementedError

    def real_port(self, names: Sequence[str]) -> RealPort:
        """A :class:`RealPort` over the floating-point variables ``names``."""
        raise NotImplementedError

    def do_step(self, t: float, h: float) -> None:
        """One communication step from ``t``; FmuError unless it succeeded."""
        raise NotImplementedError

    def reset(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Terminate and free the instance (its unpacked FMU stays in the cache); nothing after the first call."""
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            except Exception:
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass


class FmuInstance(FmuBase):
    def __init__(self, path: Path | str, instance_name: str) -> None:
        super().__init__(path, instance_name)

        def logger(env: Any, instance: Any, status: int, category: bytes | None, message: bytes | None) -> None:
            self.log(status, category, message)

        self._logger = fmi2CallbackLoggerTYPE(logger)
        from fmpy.fmi2 import calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, free
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self._component = self.fmu.component
        self._do_step = self.fmu._functions["fmi2DoStep"]
        self._get_real = self.fmu._functions["fmi2GetReal"]
        self._set_real = self.fmu._functions["fmi2SetReal"]
        self._alive = True

    # --------------------------------------------------------------- values
    def set_start_values(self, values: dict[str, float | int]) -> None:
        for name, value in values.items():
            v = self.variables[name]
            if v.type == "Integer":
                self.call(f"setInteger({name})", self.fmu.setInteger, [v.valueReference], [int(value)])
            else:
                self.call(f"setReal({name})", self.fmu.setReal, [v.valueReference], [float(value)])

    def initialize(self, start_time: float, stop_time: float | None, start_values: dict) -> None:
        self.call("setupExperiment", self.fmu.setupExperiment, None, start_time, stop_time)
        self.call("enterInitializationMode", self.fmu.enterInitializationMode)
        self.set_start_values(start_values)
        self.call("exitInitializationMode", self.fmu.exitInitializationMode)
        if self.messages and any(m.startswith("[Error]") for m in self.messages):
            self._fail("exitInitializationMode", 3)

    def real_port(self, names: Sequence[str]) -> RealPort:
        return RealPort(self, [self.vr(n) for n in names])

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, fmi2True)
        if status > 1:
            self._fail(f"doStep(t = {t:.6g} s, h = {h:g} s)", status)

    def reset(self) -> None:
        """fmi2Reset: back to the instantiated state, with the collected log cleared."""
        self.messages.clear()
        self.call("reset", self.fmu.reset)


# fmi2GetReal/fmi2SetReal with every pointer argument as a plain address
_REAL_AT = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)


def _at(fn: Any) -> Callable[[int, int, int, int], int]:
    address = ctypes.cast(fn, ctypes.c_void_p).value
    assert address is not None
    return _REAL_AT(address)


class RealPort:
    """A fixed list of Real variables of one FMU, with preallocated C arrays.

    ``read``/``write`` exchange through ``values`` (a numpy view of the port's
    buffer), for hosts and tests that want an array; ``read_into``/``write_from``
    exchange directly with ``n`` doubles at a memory address, such as a row of a
    C-contiguous float64 array (the loop's way); ``write_joined`` gathers its
    values in the buffer first.
    """

    def __init__(self, inst: FmuBase, vrs: Sequence[int]) -> None:
        self.inst = inst
        self.n = len(vrs)
        self._vr = (fmi2ValueReference * self.n)(*vrs)
        self._buf = (fmi2Real * self.n)()
        self._c = inst._component
        self._get = inst._get_real
        self._set = inst._set_real
        self._get_at = _at(inst._get_real)
        self._set_at = _at(inst._set_real)
        self._vr_address, self._address = ctypes.addressof(self._vr), ctypes.addressof(self._buf)
        self._doubles = memoryview(self._buf).cast("B").cast("d")
        self.values = np.ctypeslib.as_array(self._buf)  # shares memory with the C buffer

    def read(self) -> np.ndarray:
        status = self._get(self._c, self._vr, self.n, self._buf)
        if status > 1:
            self.inst._fail("getReal", status)
        return self.values

    def write(self) -> None:
        """Send the current contents of ``values`` to the FMU."""
        status = self._set(self._c, self._vr, self.n, self._buf)
        if status > 1:
            self.inst._fail("setReal", status)

    def read_into(self, address: int) -> None:
        """getReal into the ``n`` doubles at ``address``."""
        status = self._get_at(self._c, self._vr_address, self.n, address)
        if status > 1:
            self.inst._fail("getReal", status)

    def write_from(self, address: int) -> None:
        """setReal from the ``n`` doubles at ``address``."""
        status = self._set_at(self._c, self._vr_address, self.n, address)
        if status > 1:
            self.inst._fail("setReal", status)

    def write_joined(self, head: memoryview[float], tail: Sequence[float]) -> None:
        """setReal from the doubles of ``head`` (e.g. a slice of a table row) followed by ``tail``."""
        m = len(head)
        self._doubles[:m] = head
        self._buf[m:] = tail
        status = self._set_at(self._c, self._vr_address, self.n, self._address)
        if status > 1:
            self.inst._fail("setReal", status)
