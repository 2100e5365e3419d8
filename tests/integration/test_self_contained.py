"""Each FMU runs the code it carries, under private, versioned package names (see master.builder.fmus).

- a host that has imported shadow ``plant_fmu``/``controller_fmu``/``fmu_support`` packages
  (first on its sys.path, with a plant that ignores the torque and a controller whose
  output is zero) gets the same closed loop, bit for bit;
- two builds of CablePlant from different sources run side by side in one process,
  each with its own behaviour;
- a traceback of an error inside an FMU names files in the FMU's unzipped resources.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("plant_fmu", "controller_fmu", "signal_fmu", "fmu_support", "master")


def copy_tree(dest: Path) -> Path:
    for name in PACKAGES:
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def patch(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, (path, old)
    path.write_text(text.replace(old, new))


RUN = """
import os, sys
shadow = sys.argv[3]
if shadow:
    sys.path.insert(0, shadow)
import controller_fmu.law_block, fmu_support.block, fmu_support.slave, plant_fmu.dynamics
assert not shadow or plant_fmu.dynamics.__file__.startswith(shadow), plant_fmu.dynamics.__file__
from master.config import RunSpec
from master.cosim import run
r = run(RunSpec(controller="pid_fontsm", stop_time=0.1), sys.argv[1], progress=False)
assert r.ok, r.message
import numpy as np
np.save(sys.argv[2], r.data)
os._exit(0)
"""


def test_a_host_with_shadow_packages_gets_the_fmus_own_results(fmu_dir, tmp_path):
    shadow = copy_tree(tmp_path / "shadow")
    patch(shadow / "plant_fmu" / "dynamics.py", "self._P_step, t, h, tau1, tau2,",
          "self._P_step, t, h, 0.0, 0.0,")  # shadow: ignores the torque
    patch(shadow / "controller_fmu" / "law_block.py", "return self.law.evaluate(self.x)",
          "return [0.0 * v for v in self.law.evaluate(self.x)]")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    results = {}
    for label, path in (("normal", ""), ("shadowed", str(shadow))):
        out = tmp_path / f"{label}.npy"
        p = subprocess.run([sys.executable, "-c", RUN, str(fmu_dir), str(out), path], env=env,
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr[-2000:]
        results[label] = np.load(out)
    assert results["normal"].shape == (101, results["normal"].shape[1])
    assert np.array_equal(results["normal"], results["shadowed"])
    # the shadow does change what runs on the host's side: the same step in the host's plant model
    check = ("import sys; sys.path.insert(0, sys.argv[1]); from plant_fmu.dynamics import CablePlantModel; "
             "from plant_fmu.params import PlantParams; m = CablePlantModel(PlantParams()); "
             "a = m.outputs(0.0)[:2]; m.step(0.0, 1e-3, 100.0, 100.0); print(repr(m.outputs(1e-3)[2:4]))")
    shadowed = subprocess.run([sys.executable, "-c", check, str(shadow)], env=env, capture_output=True, text=True)
    normal = subprocess.run([sys.executable, "-c", check, str(ROOT)], env=env, capture_output=True, text=True)
    assert shadowed.returncode == normal.returncode == 0 and shadowed.stdout != normal.stdout


SIDE_BY_SIDE = """
import os, sys
from master.fmi import FmuInstance
paths = sys.argv[1:3]

def run(insts, n=100):
    ports = [(i.real_port(["tau[1]", "tau[2]"]), i.real_port(["q[1]", "q[2]"])) for i in insts]
    out = [[] for _ in insts]
    for k in range(n):
        for j, (inst, (tau, q)) in enumerate(zip(insts, ports)):
            tau.values[0] = tau.values[1] = 1.0
            tau.write()
            inst.do_step(k * 1e-3, 1e-3)
            q.read()
            out[j].append(tuple(q.values))
    return out

def open_(path, name):
    inst = FmuInstance(path, name)
    inst.initialize(0.0, 1.0, {})
    return inst

alone = []
for j, path in enumerate(paths):
    inst = open_(path, f"alone{j}")
    g = inst.real_port(["g"]); g.read()
    alone.append((g.values[0], run([inst])[0]))
    inst.close()
both = [open_(p, f"both{j}") for j, p in enumerate(paths)]
together = run(both)
for inst in both:
    inst.close()
print(repr([float(a[0]) for a in alone]))
print(together[0] == alone[0][1], together[1] == alone[1][1], alone[0][1] != alone[1][1])
os._exit(0)
"""


def test_two_builds_from_different_sources_run_side_by_side_in_one_process(fmu_dir, tmp_path):
    other = copy_tree(tmp_path / "other")
    patch(other / "plant_fmu" / "params.py", 'param(9.8, "gravitational acceleration"',
          'param(1.62, "gravitational acceleration"')
    env = {**os.environ, "PYTHONPATH": str(other)}
    build = subprocess.run([sys.executable, "-c", "import sys; from master.builder.fmus import build_all; "
                            "build_all(sys.argv[1], names={'CablePlant'}, log=None)", str(tmp_path / "fmus")],
                           env=env, capture_output=True, text=True, cwd=other)
    assert build.returncode == 0, build.stderr[-2000:]
    paths = [str(fmu_dir / "CablePlant.fmu"), str(tmp_path / "fmus" / "CablePlant.fmu")]
    p = subprocess.run([sys.executable, "-c", SIDE_BY_SIDE, *paths], env={**os.environ, "PYTHONPATH": str(ROOT)},
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split("\n")[:2] == ["[9.8, 1.62]", "True True True"]


TRACEBACK = """
import os, sys
from pathlib import Path
from master.fmi import FmuError, FmuInstance
inst = FmuInstance(sys.argv[1], "plant")
inst.initialize(0.0, 1.0, {})
port = inst.real_port(["tau[1]"])
port.values[0] = float("nan")
port.write()
try:
    inst.do_step(0.0, 1e-3)
except FmuError as exc:
    print(Path(inst.fmu.unzipDirectory) / "resources")
    print(exc.log)
os._exit(0)
"""


def test_a_traceback_inside_an_fmu_names_its_unzipped_resources(fmu_dir):
    """The FMU's first instantiation in a process (a later one reuses the modules it imported)."""
    p = subprocess.run([sys.executable, "-c", TRACEBACK, str(fmu_dir / "CablePlant.fmu")],
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    resources, *message = p.stdout.splitlines()
    files = [line.split('"')[1] for line in message if line.strip().startswith("File ")]
    assert files and all(Path(f).is_relative_to(resources) for f in files), (files, resources)
    assert any(f.endswith("_CablePlant_plant_fmu/plant_block.py") for f in files)  # the FMU's private copy
    assert any("input tau = (nan, 0.0) N.m is not allowed" in line for line in message)
