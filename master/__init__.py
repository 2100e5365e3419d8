"""cable-cosim's fmpy-based master: the closed loop of the plant and controller FMUs, studies and exports.

The API a user needs, as the command line uses it::

    from master import RunSpec, build_fmus, read_result, run
    fmus = build_fmus("fmus")                              # build the FMUs if missing or stale
    result = run(RunSpec(controller="pid_nftsm", stop_time=8.0), "fmus")
    print(result.status, result.column("plant.q[1]")[-1])

    from master import run_study, compare, run_tune
    runs = run_study("studies/robustness.toml", out="results/robustness")   # a pandas DataFrame
    compare(out_dir="results/compare")
    trials = run_tune("studies/tune_small.toml", out="results/tune")       # a pandas DataFrame

- :class:`RunSpec`: one run's settings, validated when made (:mod:`master.config`);
- :func:`run`: one co-simulation (:mod:`master.cosim`), a :class:`master.cosim.RunResult`;
- :func:`build_fmus`: build the FMUs into a folder (:func:`master.builder.fmus.build_all`);
- :func:`run_study`, :func:`compare`: studies on Dask (:mod:`master.studies`);
- :func:`run_tune`: every law tuned by Optuna with the same budget, on the same engine (:mod:`master.studies.tune`);
- :func:`read_result`: a run's CSV and JSON sidecar;
- :func:`controllers`, :func:`get_controller`: the controller registry (:mod:`master.registry`).

The names are imported on first use, so that ``import master`` stays cheap.
"""
from __future__ import annotations

import importlib
from typing import Any

_API = {
    "RunSpec": "master.config:RunSpec",
    "run": "master.cosim:run",
    "RunResult": "master.cosim:RunResult",
    "build_fmus": "master.builder.fmus:build_all",
    "run_study": "master.studies.study:run_study",
    "compare": "master.studies.compare:compare",
    "run_tune": "master.studies.tune:run_tune",
    "read_result": "master.results.files:read_result",
    "controllers": "master.registry:controllers",
    "get_controller": "master.registry:get_controller",
    "ConfigError": "master.errors:ConfigError",
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name].split(":")
    except KeyError:
        raise AttributeError(f"module 'master' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
