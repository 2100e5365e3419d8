"""Shared fixtures: the real FMUs are built once per test session with PythonFMU."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """A folder with every FMU freshly built from the working tree's sources."""
    from master.builder.fmus import build_all

    out = tmp_path_factory.mktemp("fmus")
    build_all(out, force=True, log=None)
    return out


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory):
    """A folder with every FMI 3.0 FMU freshly built from the working tree's sources (PythonFMU3)."""
    from master.builder.fmus import build_all

    out = tmp_path_factory.mktemp("fmus3")
    build_all(out, force=True, log=None, fmi_version=3)
    return out


@pytest.fixture(scope="session")
def fmus(fmu_dir, fmu3_dir, tmp_path_factory):
    """One FMU folder laid out as the product's ``fmus/``: the FMI 2.0 FMUs, and the FMI 3.0 ones in ``fmi3/``
    (copies of the session's fresh builds, so that nothing is rebuilt)."""
    import shutil

    out = tmp_path_factory.mktemp("both") / "fmus"
    shutil.copytree(fmu_dir, out)
    shutil.copytree(fmu3_dir, out / "fmi3")
    return out


@pytest.fixture(scope="module")
def client():
    """A Dask client of a LocalCluster of 2 worker processes, one per test module that asks for it."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as c:
        yield c


_EXIT: dict[str, int] = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Leave the test process without PythonFMU 0.7.0's double free at exit.

    The FMU binaries loaded by the tests release a static shared_ptr twice when
    the process exits (see master.fmi.hard_exit), which makes glibc abort now
    and then and would turn a green run red. After pytest has printed its
    summary and every plugin has unconfigured, end the process with the
    session's own exit status. Set CABLE_COSIM_NORMAL_EXIT=1 to exit normally.
    """
    import os

    if "status" in _EXIT and os.environ.get("CABLE_COSIM_NORMAL_EXIT") != "1":
        from master.fmi import hard_exit
        hard_exit(_EXIT["status"])
