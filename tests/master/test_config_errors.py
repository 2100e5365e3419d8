"""Bad input gets a clear error naming the parameter, its value and what is allowed."""
import math

import pytest

from master.cli.main import main
from master.cosim import ConfigError, RunConfig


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
    ({"overrides": {"plant.mass": 1.0}}, r"plant has no parameter named 'mass'; allowed names: m1, m2"),
    ({"overrides": {"controller.Kp[1]": 1.0}},
     r"controller has no parameter named 'Kp\[1\]'; allowed names: .*K_p\[1\]"),
    ({"overrides": {"m2": 1.0}}, r"--set m2: the name must be COMPONENT.VARIABLE"),
    ({"overrides": {"controller.sample_period": 0.002}}, r"sample_period is not allowed: it is set from --step"),
    ({"overrides": {"reference.period[1]": 0.0}, "scenario": "triangle"}, r"reference parameter period\[1\] = 0.0"),
])
def test_bad_config_is_rejected_with_a_clear_message(kwargs, pattern):
    with pytest.raises(ConfigError, match=pattern):
        RunConfig(**kwargs).validate()


def test_good_overrides_are_resolved():
    rc = RunConfig(overrides={"plant.m2": 1.5, "controller.K_p[1]": 50.0, "plant.n_substeps": 8}).validate()
    assert rc.plant.m2 == 1.5 and rc.plant.n_substeps == 8
    assert rc.controller.K_p == (50.0, 60.0)
    plant_start, ctrl_start = rc.fmu_start_values()
    assert plant_start == {"m2": 1.5, "n_substeps": 8}
    assert ctrl_start == {"K_p[1]": 50.0, "sample_period": 1e-3}


@pytest.mark.parametrize("argv, pattern", [
    (["--set", "plant.m2"], r"write NAME=VALUE"),
    (["--set", "plant.m2=heavy"], r"--set plant.m2='heavy' is not allowed: the value must be a number"),
    (["--set", "plant.n_substeps=2.5"], r"the value must be an integer"),
    (["--set", "plant.m1=nan"], r"the value must be finite"),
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
