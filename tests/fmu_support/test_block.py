"""Block, BlockMethods and the FMU state, driven in this process through toy slaves (no built FMU)."""
from __future__ import annotations

import ast
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real

from fmu_support import fmu_state
from fmu_support.block import Block, all_finite, require_finite
from tests.fmu_support.toys import Driver, Integrator, Summer

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------ variables
def test_the_variables_their_units_and_their_dependencies():
    slave = Summer(instance_name="test")
    v = {var.name: var for var in slave.vars.values()}
    assert list(v) == ["k[1]", "k[2]", "n", "sample_period", "u[1]", "u[2]", "v[1]", "v[2]",
                       "y[1]", "y[2]", "s[1]", "s[2]"]
    assert isinstance(v["n"], Integer) and isinstance(v["k[1]"], Real)
    assert all(v[n].causality == Fmi2Causality.parameter and v[n].variability == Fmi2Variability.fixed
               for n in ("k[1]", "n", "sample_period"))
    assert v["u[2]"].causality == Fmi2Causality.input and v["y[1]"].causality == Fmi2Causality.output
    assert v["k[2]"].description == "gain (joint 2); allowed: > 0"
    block = slave.block
    assert block.units == {"k[1]": "1/s", "k[2]": "1/s", "n": "1", "sample_period": "s", "u[1]": "N", "u[2]": "N",
                           "v[1]": "m", "v[2]": "m", "y[1]": "N", "y[2]": "N", "s[1]": "N", "s[2]": "N"}
    assert block.dependencies == {"y[1]": ["u[1]"], "y[2]": ["u[2]"], "s[1]": [], "s[2]": []}
    assert block.feeds == [frozenset({0}), frozenset({1}), frozenset(), frozenset()]
    assert (slave.author, slave.license, slave.description) == ("cable-cosim", "MIT", "a toy sampled-data block")


def test_parameters_are_live_until_exit_initialization_and_fixed_after():
    d = Driver(Summer)
    d.slave.set_real([d.vr["k[2]"]], [5.0])
    d.slave.set_integer([d.vr["n"]], [7])
    assert d.block.params == {"k[1]": 1.0, "k[2]": 5.0, "n": 7}
    assert d.slave.get_real([d.vr["k[2]"]]) == [5.0] and d.slave.get_integer([d.vr["n"]]) == [7]
    d.init()
    assert d.block.gains.k == (1.0, 5.0)
    with pytest.raises(ValueError, match=r"parameter k\[1\] has variability fixed: it can be set only before "
                                         r"fmi2ExitInitializationMode"):
        d.slave.set_real([d.vr["k[1]"]], [2.0])
    assert d.block.params["k[1]"] == 1.0


# ---------------------------------------------------------------- fast access
def test_get_real_plans_read_adjacent_reordered_and_mixed_value_references():
    d = Driver(Summer)
    d.init()
    d.set(u_1=3.0, u_2=4.0)
    vr = d.vr
    assert d.get("y[1]", "y[2]") == [3.0, 8.0]  # adjacent, in order: a slice
    assert d.get("y[2]", "y[1]") == [8.0, 3.0]  # reordered
    assert d.get("s[2]", "u[1]", "k[2]") == [0.0, 3.0, 2.0]  # any variables: their getters
    same = (vr["y[1]"], vr["y[2]"])
    assert d.slave.get_real(same) == d.slave.get_real(same) == [3.0, 8.0]  # the same tuple: the plan of the last call
    d.set(u_1=1.0, u_2=1.0)
    assert d.slave.get_real(same) == [1.0, 2.0]  # a cached plan reads the current values
    with pytest.raises(TypeError, match=r"no Real variable has valueReference 999"):
        d.slave.get_real([999])
    with pytest.raises(TypeError, match=r"no Real variable has valueReference 2"):
        d.slave.get_real([d.vr["n"]])  # an Integer


def test_set_real_plans_write_inputs_and_refuse_outputs():
    d = Driver(Summer)
    d.init()
    vr = d.vr
    d.slave.set_real([vr["u[2]"], vr["u[1]"]], [2.0, 1.0])  # reordered
    assert d.block.x[:2] == [1.0, 2.0]
    d.slave.set_real([vr["v[1]"], vr["v[2]"]], [5.0, 6.0])
    assert d.block.x == [1.0, 2.0, 5.0, 6.0]
    with pytest.raises(ValueError, match=r"1 values for 2 value references"):
        d.slave.set_real((vr["u[1]"], vr["u[2]"]), [1.0])
    with pytest.raises(TypeError, match=r"y\[1\] \(valueReference 8\) is an output: only inputs and parameters can "
                                        r"be set"):
        d.slave.set_real([vr["y[1]"]], [1.0])


def test_a_full_plan_cache_still_serves_every_call():
    d = Driver(Summer)
    d.init()
    ys = [d.vr["y[1]"], d.vr["y[2]"], d.vr["s[1]"], d.vr["s[2]"]]
    combos = [tuple(ys[i] for i in range(4) if mask >> i & 1) for mask in range(1, 16)]
    d.block.MAX_PLANS = 4
    for key in combos * 2:
        assert len(d.slave.get_real(key)) == len(key)
    assert len(d.block._get_plans) == 4


def test_all_finite_and_require_finite():
    assert all_finite([1.0, -2.0, 0.0]) and all_finite([])
    assert all_finite([1e308, 1e308])  # the sum overflows, every value is finite
    assert not all_finite([1.0, float("nan")]) and not all_finite([float("inf"), float("-inf")])
    require_finite(["a", "b"], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"^input b = nan, c = -inf is not allowed: inputs must be finite$"):
        require_finite(["a", "b", "c"], [1.0, float("nan"), float("-inf")])


# -------------------------------------------------------------- BlockMethods
def test_the_slave_methods_are_the_blocks_bound_methods_kept_on_the_instance():
    slave = Summer(instance_name="test")
    roles = {"setup_experiment": "setup_experiment", "exit_initialization_mode": "exit_initialization_mode",
             "do_step": "do_step", "get_real": "get_real", "set_real": "set_real", "_get_fmu_state": "get_state",
             "_set_fmu_state": "set_state", "_fmu_state_to_bytes": "state_to_bytes",
             "_fmu_state_from_bytes": "state_from_bytes"}
    for name in roles:
        assert name not in vars(slave)
    for name, method in roles.items():
        bound = getattr(slave, name)
        assert bound.__self__ is slave.block and bound.__func__ is getattr(type(slave.block), method)
        assert vars(slave)[name] == bound  # found on the instance from now on
    assert "enter_initialization_mode" not in vars(slave) and slave.terminate() is None  # Fmi2Slave's own


def test_every_instance_has_its_own_block():
    a, b = Integrator(instance_name="a"), Integrator(instance_name="b")
    assert a.do_step.__self__ is a.block and b.do_step.__self__ is b.block and a.block is not b.block


def test_in_fmu_support_only_slave_imports_pythonfmu_and_only_slave3_pythonfmu3_at_run_time():
    """Imports under ``if TYPE_CHECKING:`` are for the type checker only."""
    libraries = ("pythonfmu", "pythonfmu3", "fmpy")
    importers: dict[str, set[str]] = {}
    for path in sorted((ROOT / "fmu_support").glob("*.py")):
        tree = ast.parse(path.read_text())
        checked = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and ast.unparse(node.test) == "TYPE_CHECKING" for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in checked:
                continue
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else \
                [a.name for a in node.names] if isinstance(node, ast.Import) else []
            for name in names:
                if name.split(".")[0] in libraries:
                    importers.setdefault(name.split(".")[0], set()).add(path.name)
    assert importers == {"pythonfmu": {"slave.py"}, "pythonfmu3": {"slave3.py"}}


# ----------------------------------------------------------------- FMU state
def test_get_state_is_a_copy_that_set_state_restores_again_and_again():
    d = Driver(Summer)
    d.init()
    for k in range(3):
        d.set(u_1=1.0 + k, u_2=2.0)
        d.step(k * 1e-3, 1e-3)
    saved = d.slave._get_fmu_state()
    runs = []
    for _ in range(2):
        d.slave._set_fmu_state(saved)
        assert d.block.s == [6.0, 12.0] and d.block.samples == 3 and d.block.t == 3e-3
        d.set(u_1=10.0, u_2=10.0)
        out = d.get("y[1]", "y[2]")
        d.step(3e-3, 1e-3)
        runs.append((out, d.get("s[1]", "s[2]"), list(d.block.s)))
    # after doStep(t_3, h) the outputs hold sample 3 (s_3 = 6, 12); the committed state is s_4
    assert runs[0] == runs[1] == ([16.0, 32.0], [6.0, 12.0], [16.0, 32.0])
    assert saved["model"] == [6.0, 12.0]  # setting the state and stepping on did not change it


def test_a_serialized_state_round_trips_and_names_its_fmu(tmp_path):
    (tmp_path / fmu_state.BUILD_STAMP).write_text(json.dumps({"source_hash": "abc123"}))
    a = Summer(instance_name="a", resources=str(tmp_path))
    state = a._get_fmu_state()
    data = a._fmu_state_to_bytes(state)
    assert pickle.loads(data)["source"] == "abc123" and pickle.loads(data)["model"] == "Summer"
    assert a._fmu_state_from_bytes(data) == state
    b = Summer(instance_name="b")  # no resources: another build
    with pytest.raises(ValueError, match=r"the serialized state is of Summer \(format 'cable-cosim FMU state 1', "
                                         r"source 'abc123'\): expected a state of Summer \(format 'cable-cosim FMU "
                                         r"state 1', source ''\)"):
        b._fmu_state_from_bytes(data)
    with pytest.raises(ValueError, match=r"the serialized state is of Summer .* expected a state of Integrator"):
        Integrator(instance_name="c", resources=str(tmp_path))._fmu_state_from_bytes(data)
    with pytest.raises(ValueError, match=r"not a serialized FMU state of cable-cosim \(UnpicklingError: "):
        a._fmu_state_from_bytes(b"not a state")


def test_identity_reads_the_build_stamp_and_falls_back_to_no_source(tmp_path):
    assert fmu_state.identity("M", None) == ("M", "")
    assert fmu_state.identity("M", str(tmp_path)) == ("M", "")  # no stamp
    (tmp_path / fmu_state.BUILD_STAMP).write_text("{not json")
    assert fmu_state.identity("M", str(tmp_path)) == ("M", "")
    (tmp_path / fmu_state.BUILD_STAMP).write_text(json.dumps({"source_hash": 42}))
    assert fmu_state.identity("M", str(tmp_path)) == ("M", "42")


class _Slots:
    __slots__ = ("a", "b")

    def __init__(self) -> None:
        self.a, self.b = [1.0, 2.0], np.arange(3.0)


class _Outer:
    def __init__(self) -> None:
        self.inner = _Slots()
        self.n = 3
        self.history = {"x": [0.5]}
        self.cache = "skipped"


def test_capture_and_restore_copy_nested_project_objects():
    obj = _Outer()
    saved = fmu_state.capture(obj, skip=("cache",))
    assert set(saved) == {"inner", "n", "history"} and saved["inner"][0] == "object"
    obj.inner.a.append(3.0)
    obj.inner.b[0] = 9.0
    obj.history["x"][0] = 7.0
    obj.n = 4
    obj.cache = "changed"
    inner = obj.inner
    fmu_state.restore(obj, saved)
    assert obj.inner is inner  # restored in place
    assert obj.inner.a == [1.0, 2.0] and list(obj.inner.b) == [0.0, 1.0, 2.0]
    assert obj.history == {"x": [0.5]} and obj.n == 3 and obj.cache == "changed"
    obj.inner.a.append(5.0)
    fmu_state.restore(obj, saved)  # the saved data stayed untouched
    assert obj.inner.a == [1.0, 2.0]


def test_the_base_block_leaves_the_exchange_rule_to_subclasses():
    block = Summer(instance_name="test").block
    for method, args in ((Block.do_step, (0.0, 1e-3)), (Block.exit_initialization_mode, ())):
        with pytest.raises(NotImplementedError):
            method(block, *args)
