"""A native C host (tests/integration/fmi3_exit_host.c) runs the FMI 3.0 FMUs and returns from main.

All seven FMUs in one host process, the sampled-data ones in Event Mode, the others in Step Mode:
20 runs exit 0 and print the last FMU's outputs (3 more also unload the libraries with dlclose),
every run gives the same values, and under valgrind no invalid access involves the library or the
exit handlers. The host's environment is ``cable-cosim env``'s (master.export.host).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fmpy import read_model_description

from master.builder import native
from tests.integration.test_native_export import valgrind_findings

pytestmark = pytest.mark.fmu
HERE = Path(__file__).resolve().parent
NAMES = ("PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay", "CablePlant")  # the plant's outputs printed
RUNS = 20
DLCLOSE_RUNS = 3


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    gcc, fmi = native.compiler(), native.fmi_include()
    if gcc is None or fmi is None:
        pytest.skip("no C compiler or no FMI headers")
    exe = tmp_path_factory.mktemp("fmi3_host") / "fmi3_exit_host"
    proc = subprocess.run([gcc, "-O1", "-Wall", "-Wextra", "-Werror", f"-I{fmi}", "-o", str(exe),
                           str(HERE / "fmi3_exit_host.c"), "-ldl"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def fmu_args(fmu: Path, unzip: Path) -> list[str]:
    """The host's five arguments for an FMU extracted to ``unzip``: its outputs are read after each step."""
    if not unzip.exists():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzip)
    md = read_model_description(str(fmu), validate=False)
    outs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "output")
    lib = unzip / "binaries" / "x86_64-linux" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(lib), md.guid, str(unzip / "resources") + "/", "1" if md.coSimulation.hasEventMode else "0", outs]


def env() -> dict[str, str]:
    from master.export.host import native_env

    out = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **native_env()}
    assert "LD_PRELOAD" in out, "no shared libpython found for a native host"
    return out


def test_a_native_host_with_every_fmi3_fmu_returns_from_main_with_exit_status_0(fmu3_dir, host, tmp_path):
    args = [a for name in NAMES for a in fmu_args(fmu3_dir / f"{name}.fmu", tmp_path / name)]

    def one(unload: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(host), "100", "0.001", unload, *args], capture_output=True, text=True, env=env(),
                              timeout=120)

    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        runs = list(pool.map(one, ["0"] * RUNS + ["1"] * DLCLOSE_RUNS))
    codes = [p.returncode for p in runs]
    print(f"\nnative FMI 3.0 host, 7 FMUs per process: exit statuses {codes}")
    assert codes == [0] * (RUNS + DLCLOSE_RUNS), [p.stderr[-600:] for p in runs if p.returncode]
    outputs = {p.stdout for p in runs}
    assert len(outputs) == 1, outputs
    done, time, *values = outputs.pop().split()
    assert done == "done" and float(time.removeprefix("t=")) == 0.1, time
    assert len(values) == 12 and sum(float(v) != 0.0 for v in values) >= 8, values  # the plant's outputs moved
    assert all(p.stderr == "" for p in runs)


def test_valgrind_finds_no_invalid_access_in_the_fmi3_library_or_at_exit(fmu3_dir, host, tmp_path):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed (apt-get install -y valgrind)")
    plant = fmu_args(fmu3_dir / "CablePlant.fmu", tmp_path / "CablePlant")
    ctrl = fmu_args(fmu3_dir / "PidFontsm.fmu", tmp_path / "PidFontsm")
    proc = subprocess.run([valgrind, "--num-callers=40", "--errors-for-leak-kinds=none", str(host), "20", "0.001",
                           "0", *plant, *ctrl], capture_output=True, text=True, env=env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("done t=0.02")
    hits = valgrind_findings(proc.stderr, plant[0]) + valgrind_findings(proc.stderr, ctrl[0])
    assert not hits, "\n\n".join(hits[:3])
    assert "ERROR SUMMARY" in proc.stderr
