"""Bad input gets a clear error naming the parameter, its value and what is allowed."""
import hashlib
import json
import math

import pytest

from fmu_support.paramspec import flat_dict
from master.cli.main import main
from master.config import RunSpec
from master.errors import ConfigError


@pytest.mark.parametrize("kwargs, pattern", [
    ({"step": 0.0}, r"step = 0.0 is not allowed: must be a finite number > 0"),
    ({"step": -1e-3}, r"step = -0.001 is not allowed"),
    ({"step": math.nan}, r"step = nan is not allowed"),
    ({"stop_time": math.inf}, r"stop-time = inf is not allowed"),
    ({"stop_time": 1.0005, "step": 1e-3}, r"stop-time = 1.0005 is not allowed: must be a whole number of steps"),
    ({"tde_delay_steps": 0}, r"tde-delay-steps = 0 is not allowed: must be an integer >= 1"),
    ({"coupling": "parallel"}, r"coupling = 'parallel' is not allowed: choose one of gauss-seidel, jacobi"),
    ({"scenario": "square"}, r"scenario = 'square' is not allowed: choose one of sine, triangle"),
    ({"controller": "lqr"}, r"controller = 'lqr' is not allowed: choose one of"),
    ({"overrides": {"plant.m2": -1.0}}, r"plant parameter m2 = -1.0 is not allowed: must be finite and > 0"),
    ({"overrides": {"controller.K_p[1]": -5.0}}, r"controller parameter K_p\[1\] = -5.0 is not allowed"),
    ({"overrides": {"controller.b_1[2]": 1.2}}, r"controller parameter b_1\[2\] = 1.2 is not allowed: .*\(0, 1\)"),
    ({"overrides": {"controller.c_2[1]": 0.0}}, r"controller parameter c_2\[1\] = 0.0 is not allowed"),
    ({"overrides": {"controller.k_1_min[1]": 20.0}}, r"k_1_min\[1\].*20.*k_1_max\[1\]"),
    ({"overrides": {"plant.k_p[1]": math.inf}}, r"plant parameter k_p\[1\] = inf is not allowed"),
    ({"overrides": {"plant.n_substeps": 0}}, r"plant parameter n_substeps = 0 is not allowed: must be an integer >= 1"),
    ({"overrides": {"plant.mass": 1.0}}, r"plant has no parameter named 'mass' \(the plant\) \(cable-cosim info "
                                          r"fmus/CablePlant.fmu lists its \d+ parameters\)"),
    ({"overrides": {"controller.Kp[1]": 1.0}},
     r"controller has no parameter named 'Kp\[1\]' \(controller pid_fontsm\); did you mean K_p\[1\]\?"),
    ({"overrides": {"reference.period[1]": 4.0}},
     r"reference has no parameter named 'period\[1\]' \(the sine reference\); it belongs to the triangle "
     r"reference \(--scenario triangle\)"),
    ({"overrides": {"controller.lambda_1[1]": 4.0}},
     r"controller has no parameter named 'lambda_1\[1\]' \(controller pid_fontsm\); it belongs to tde_smc"),
    ({"overrides": {"plant.n_substeps": 2.5}}, r"plant parameter n_substeps = 2.5 is not allowed: must be an integer"),
    ({"overrides": {"plant.n_substeps": "two"}}, r"plant parameter n_substeps = 'two' is not allowed: must be an "
                                                 r"integer, an integer >= 1"),
    ({"controller": "pid_fontsn"}, r"controller = 'pid_fontsn' is not allowed: did you mean pid_fontsm\?"),
    ({"overrides": {"m2": 1.0}}, r"--set m2: the name must be COMPONENT.VARIABLE"),
    ({"overrides": {"controller.sample_period": 0.002}}, r"sample_period is not allowed: it is set from --step"),
    ({"overrides": {"reference.period[1]": 0.0}, "scenario": "triangle"}, r"reference parameter period\[1\] = 0.0"),
])
def test_bad_config_is_rejected_with_a_clear_message(kwargs, pattern):
    with pytest.raises(ConfigError, match=pattern):
        RunSpec(**kwargs)


def test_good_overrides_are_resolved_typed_and_every_parameter_is_a_start_value():
    rc = RunSpec(overrides={"plant.m2": "1.5", "controller.K_p[1]": 50, "plant.n_substeps": "8"})
    assert rc.plant.m2 == 1.5 and rc.plant.n_substeps == 8
    assert rc.controller_params.K_p == (50.0, 60.0)
    assert rc.overrides == {"plant.m2": 1.5, "controller.K_p[1]": 50.0, "plant.n_substeps": 8}
    assert type(rc.overrides["plant.n_substeps"]) is int and type(rc.overrides["controller.K_p[1]"]) is float
    start = rc.start_values()
    assert start["plant"]["m2"] == 1.5 and start["plant"]["n_substeps"] == 8 and start["plant"]["m1"] == 1.0
    assert start["controller"]["K_p[1]"] == 50.0 and start["controller"]["sample_period"] == 1e-3
    assert len(start["controller"]) == len(flat_dict(rc.controller_params)) + 1
    assert start["reference"]["scenario"] == 1 and start["tde"] == {"n_L": 1, "sample_period": 1e-3}


def test_the_run_id_is_that_of_the_configuration():
    a = RunSpec(overrides={"plant.m2": 1.5})
    assert a.run_id == RunSpec(overrides={"plant.m2": "1.50"}).run_id == RunSpec(**a.to_dict()).run_id
    assert a.run_id != RunSpec(overrides={"plant.m2": 1.5}, stop_time=10.0).run_id
    expected = hashlib.sha256(json.dumps(a.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
    assert a.run_id == expected and len({a, RunSpec(**a.to_dict())}) == 1
    assert RunSpec(controller="pid1", scenario="triangle").is_default and not a.is_default


@pytest.mark.parametrize("argv, pattern", [
    (["--set", "plant.m2"], r"write NAME=VALUE"),
    (["--set", "plant.m2=heavy"], r"plant parameter m2 = 'heavy' is not allowed: must be a number"),
    (["--set", "plant.n_substeps=2.5"], r"plant parameter n_substeps = '2.5' is not allowed: must be an integer"),
    (["--set", "plant.m1=nan"], r"plant parameter m1 = nan is not allowed: must be finite"),
    (["--step", "0"], r"step = 0.0 is not allowed"),
])
def test_cli_reports_errors_without_a_traceback(argv, pattern, capsys, tmp_path):
    rc = main(["run", "--out", str(tmp_path), "--fmu-dir", str(tmp_path / "fmus"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ")
    import re
    assert re.search(pattern, err), err
    assert not (tmp_path / "fmus").exists()  # failed fast, before building anything


def test_help_explains_every_run_option(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    for opt in ("--controller", "--scenario", "--stop-time", "--step", "--tde-delay-steps", "--coupling",
                "--set", "--out"):
        assert opt in out
    assert "[s]" in out and "default: 0.001" in out and "default: gauss-seidel" in out


def test_fmi_3_is_refused_for_a_controller_without_an_fmi3_wrapper(monkeypatch, tmp_path):
    import dataclasses

    import master.config
    from master.registry import get_controller

    bare = dataclasses.replace(get_controller("pid1"), wrapper3=tmp_path / "missing_fmu3.py")
    monkeypatch.setattr(master.config, "get_controller", lambda name: bare)
    assert RunSpec(controller="pid1").controller_spec is bare  # FMI 2.0 needs only the FMI 2.0 wrapper
    with pytest.raises(ConfigError, match=r"^fmi = 3 is not allowed for controller pid1: it has no FMI 3.0 wrapper "
                                          r"\(ControllerSpec.wrapper3, or pid_fmu3.py beside pid_fmu.py\); choose "
                                          r"fmi = 2$"):
        RunSpec(controller="pid1", fmi_version=3)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_a_local_cluster_of_no_whole_positive_number_of_workers_is_refused(workers):
    from master.studies.engine import open_client

    with pytest.raises(ConfigError, match=rf"^workers = {workers!r} is not allowed: must be an integer >= 1$"):
        with open_client(workers=workers, dashboard=False):
            pass
