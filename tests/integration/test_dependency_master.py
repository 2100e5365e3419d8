"""A dependency-ordered master (OMSimulator's weakly coupled order) over the four FMUs of the exported loop.

:class:`master.coupling.DependencyMaster` runs Reference, CablePlant, TdeDelay and the
controller FMU on the connections of :func:`master.export.loop.connections`, in the order
their ModelStructure declares. It must reproduce our Gauss-Seidel run bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from master.config import RunSpec
from master.cosim import run
from master.coupling import DependencyMaster
from master.export.loop import COMPONENTS, LoopSpec, connections, recorded_signals

pytestmark = pytest.mark.fmu
H, T = 1e-3, 2.0


def dependency_run(fmu_dir, tmp_path, config: RunSpec) -> tuple[list[str], np.ndarray]:
    """The recorded signals, row k at t_k, of the four-FMU graph stepped by DependencyMaster."""
    spec = LoopSpec(config, fmu_dir)
    fmus = {}
    for comp in COMPONENTS:
        path = str(fmu_dir / f"{spec.fmus[comp]}.fmu")
        md = read_model_description(path)
        inst = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, str(tmp_path / comp)),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp)
        inst.instantiate()
        variables = {v.name: v for v in md.modelVariables}
        for name, value in spec.parameters[comp].items():
            v = variables[name]
            if v.type == "Integer":
                inst.setInteger([v.valueReference], [int(value)])
            else:
                inst.setReal([v.valueReference], [float(value)])
        fmus[comp] = inst, md
    master = DependencyMaster(fmus, connections())
    signals = recorded_signals(spec)
    n = config.n_steps()
    rows = np.empty((n + 1, len(signals)))
    by_comp = {c: [v for cc, v in signals if cc == c] for c in COMPONENTS}
    order = [signals.index((c, v)) for c in COMPONENTS for v in by_comp[c]]

    def record(k):
        rows[k, order] = [x for c in COMPONENTS for x in master.read(c, by_comp[c])]

    try:
        master.initialize(0.0, config.stop_time)
        record(0)
        for k in range(n):
            master.step(k * H, H)
            record(k + 1)
    finally:
        for inst, _ in fmus.values():
            inst.terminate()
            inst.freeInstance()
    return [f"{c}.{v}" for c, v in signals], rows


@pytest.mark.parametrize("controller,scenario", [("pid_fontsm", "sine"), ("tde_smc", "triangle")])
def test_dependency_ordered_master_reproduces_our_gauss_seidel_run(fmu_dir, tmp_path, controller, scenario):
    config = RunSpec(controller=controller, scenario=scenario, stop_time=T, step=H, coupling="gauss-seidel")
    ours = run(config, fmu_dir, progress=False)
    assert ours.ok, ours.message
    columns, theirs = dependency_run(fmu_dir, tmp_path, config)
    diffs = {}
    for j, c in enumerate(columns):
        diffs[c] = float(np.max(np.abs(theirs[:, j] - ours.column(c))))
    groups = {}
    for c, d in diffs.items():
        g = c.split("[")[0]
        groups[g] = max(groups.get(g, 0.0), d)
    print(f"\n{controller}/{scenario}: max |dependency - gauss-seidel| per signal: "
          + ", ".join(f"{g} {d:.3g}" for g, d in groups.items()))
    assert all(d == 0.0 for d in diffs.values()), {c: d for c, d in diffs.items() if d}
