"""Benchmark: the closed loop through FMI side by side with PythonFMU's own exchange floor.

Run:  python benchmarks/exchange_floor.py [--controller C] [--stop-time 20] [--repeat 3]

The floor is the same master loop (``master.cosim.run``, Gauss-Seidel over
``master.coupling.ClosedLoop``) driving no-op PythonFMU FMUs with the real
FMUs' variable names and counts: a plant with 2 Real inputs and 12 Real
outputs, and a controller with 14 Real inputs, the law's outputs and a
``sample_period`` parameter. Their get_real returns a slice of a preallocated
list of zeros, set_real stores nothing and do_step returns True. They are built
with PythonFMU's builder and given the project's own FMI library
(``master.native``) as the real build does, so both pairs use the same C layer.

Per controller (default: all but pid2, which uses pid1's FMU) it prints the
loop's us/step with the real FMUs, the floor's us/step with the no-op FMUs,
their ratio (the target: <= 2.0) and the real-time factor; each figure
is the best of --repeat runs of --stop-time s. Also the machine and the load
average at start and end.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import zipfile
from pathlib import Path

from fmpy import read_model_description
from pythonfmu.builder import FmuBuilder

from controller_fmu.base import INPUT_NAMES
from master.builder import native
from master.builder.fmus import build_all
from master.config import RunSpec
from master.cosim import PLANT_OUTPUTS, run
from master.fmi import FmuInstance
from master.registry import controllers, get_controller

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root, for benchmarks.machine
from benchmarks.machine import cpu_model, load  # noqa: E402

DEFAULT_CONTROLLERS = ("pid_fontsm", "pid_nftsm", "pid1", "tde_smc")
PLANT_INPUTS = ("tau[1]", "tau[2]")

NOOP_SCRIPT = '''\
"""A no-op PythonFMU slave with the variables of {model}: no per-variable work."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

INPUTS = {inputs!r}
OUTPUTS = {outputs!r}
PARAMETERS = {parameters!r}


def _zero():
    return 0.0


def _ignore(value):
    pass


class {name}(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in INPUTS:
            self.register_variable(Real(n, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        getter=_zero, setter=_ignore), nested=False)
        for n in OUTPUTS:
            self.register_variable(Real(n, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        getter=_zero), nested=False)
        for n, v in PARAMETERS.items():
            self.register_variable(Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        getter=lambda v=v: v, setter=_ignore), nested=False)
        self._zeros = [0.0] * max(len(INPUTS), len(OUTPUTS))

    def get_real(self, vrs):
        return self._zeros[:len(vrs)]

    def set_real(self, vrs, values):
        pass

    def do_step(self, current_time, step_size):
        return True
'''


def build_noop(folder: Path, name: str, model: str, inputs: tuple[str, ...], outputs: tuple[str, ...],
               parameters: dict[str, float]) -> Path:
    """Build the no-op FMU ``name`` into ``folder`` and give it the project's FMI library."""
    script = folder / "src" / name / f"{name}.py"
    script.parent.mkdir(parents=True)
    script.write_text(NOOP_SCRIPT.format(model=model, name=name, inputs=inputs, outputs=outputs,
                                         parameters=parameters))
    fmu = Path(FmuBuilder.build_FMU(script, dest=folder, needsExecutionTool=False))
    library = native.library_bytes()
    if library is None:
        raise SystemExit("cannot compile the project's FMI library (master/builder/native.py): no floor with the same "
                         "C layer")
    native.install_library(fmu, library)
    with zipfile.ZipFile(fmu) as z:
        assert z.read(native.linux_member(name)) == library
    return fmu


def interface(fmu: Path) -> tuple[list[str], list[str]]:
    """The names of an FMU's Real inputs and outputs."""
    md = read_model_description(str(fmu), validate=False)
    return ([v.name for v in md.modelVariables if v.type == "Real" and v.causality == "input"],
            [v.name for v in md.modelVariables if v.type == "Real" and v.causality == "output"])


def loop_us(spec: RunSpec, plant_path: Path, ctrl_path: Path, repeat: int) -> float:
    """Best loop time per step (us) of ``repeat`` runs of the master's loop over one instantiated pair."""
    plant, ctrl = FmuInstance(plant_path, "plant"), FmuInstance(ctrl_path, "controller")
    try:
        best = float("inf")
        for _ in range(repeat):
            res = run(spec, instances=(plant, ctrl))
            if not res.ok:
                raise SystemExit(f"{plant_path.name} + {ctrl_path.name}: {res.status}: {res.message}")
            best = min(best, res.timing["loop_s"])
    finally:
        plant.close()
        ctrl.close()
    return best / spec.n_steps() * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", action="append", choices=tuple(controllers()),
                    help="repeatable; default: " + ", ".join(DEFAULT_CONTROLLERS))
    ap.add_argument("--scenario", default="sine")
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    names = args.controller or list(DEFAULT_CONTROLLERS)

    print(f"machine: {os.cpu_count()} cores, {cpu_model()}")
    print(f"load average at start: {load()}")
    print(f"{args.stop_time:g} s, step 1 ms, best of {args.repeat} runs; floor: no-op PythonFMU FMUs, same loop")
    print(f"{'controller':<12}{'loop us/step':>14}{'floor us/step':>15}{'ratio':>8}{'real-time x':>13}")
    with tempfile.TemporaryDirectory(prefix="exchange_floor_") as tmp:
        real_dir, noop_dir = Path(tmp) / "real", Path(tmp) / "noop"
        entries = {n: get_controller(n) for n in names}
        real = build_all(real_dir, names={"CablePlant", *(e.fmu for e in entries.values())}, log=None)
        noop_dir.mkdir()
        noop_plant = None
        for name, entry in entries.items():
            cfg = RunSpec(controller=name, scenario=args.scenario, stop_time=args.stop_time)
            start = cfg.start_values()  # the no-op FMUs take the same parameters as the real ones
            if noop_plant is None:
                noop_plant = build_noop(noop_dir, "NoopCablePlant", "CablePlant", PLANT_INPUTS, PLANT_OUTPUTS,
                                        start["plant"])
            noop_ctrl = noop_dir / f"Noop{entry.fmu}.fmu"
            if not noop_ctrl.exists():
                noop_ctrl = build_noop(noop_dir, f"Noop{entry.fmu}", entry.fmu, tuple(INPUT_NAMES),
                                       tuple(entry.law.output_names()), start["controller"])
            for a, b in ((real["CablePlant"], noop_plant), (real[entry.fmu], noop_ctrl)):
                if interface(a) != interface(b):
                    raise SystemExit(f"{b.name}: its Real inputs and outputs differ from {a.name}'s")
            us = loop_us(cfg, real["CablePlant"], real[entry.fmu], args.repeat)
            floor = loop_us(cfg, noop_plant, noop_ctrl, args.repeat)
            rtf = 1e6 * cfg.step / us
            print(f"{name:<12}{us:>14.1f}{floor:>15.1f}{us / floor:>8.2f}{rtf:>13.1f}", flush=True)
    print(f"load average at end: {load()}")


if __name__ == "__main__":
    main()
