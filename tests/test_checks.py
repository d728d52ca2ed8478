"""The shared validators of :mod:`teleop_gym.checks`, and that no module keeps its own."""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from teleop_gym import checks

PACKAGE = Path(checks.__file__).resolve().parent


def _refused(call, name, value, *args, **kwargs):
    """``call(name, value, ...)`` raises the one dialect, naming ``name`` and ``value``."""
    pattern = rf"^{re.escape(name)} must be .+, actual value: {re.escape(repr(value))}$"
    with pytest.raises(ValueError, match=pattern):
        call(name, value, *args, **kwargs)


# --- each validator: accepts, refuses in the dialect ---------------------------------------


@pytest.mark.parametrize("value", [0, -3, 2.5, np.float32(1.5), np.int64(7), 1e300])
def test_finite_accepts_real_numbers_as_float(value):
    out = checks.finite("x", value)
    assert type(out) is float and out == float(value)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "1.0", None, True, [1.0]])
def test_finite_refuses(value):
    _refused(checks.finite, "faults[2].duration", value)


def test_positive_and_nonnegative():
    assert checks.positive("dt", 1e-3, "s") == 1e-3
    assert checks.nonnegative("delay", 0, "s") == 0.0
    for value in (0, -1e-9, math.nan, "a"):
        _refused(checks.positive, "dt", value, "s")
    for value in (-1e-9, math.inf, False):
        _refused(checks.nonnegative, "delay", value, "s")
    with pytest.raises(ValueError, match=r"^dt must be > 0 s, actual value: 0$"):
        checks.positive("dt", 0, "s")


def test_probability():
    assert checks.probability("p", 0) == 0.0
    assert checks.probability("p", 1, upper_closed=True) == 1.0
    _refused(checks.probability, "p", 1)
    _refused(checks.probability, "p", -0.1, upper_closed=True)
    _refused(checks.probability, "p", 1.5, upper_closed=True)


def test_rate_bound():
    assert checks.rate_bound("rate_max", 0) == 0.0
    assert checks.rate_bound("rate_max", 0.99) == 0.99
    for value in (1.0, 1.5, -0.1, math.nan, "fast"):
        _refused(checks.rate_bound, "rate_max", value)
    with pytest.raises(ValueError, match="Assumption 1"):
        checks.rate_bound("rate_max", 1.0)


def test_declared_bound():
    assert checks.declared_bound("t_max", None, 0.35) == 0.35
    assert checks.declared_bound("t_max", 0.5, 0.35) == 0.5
    assert checks.declared_bound("t_max", 0.35 - 1e-12, 0.35, tolerance=1e-9) == 0.35 - 1e-12
    _refused(checks.declared_bound, "t_max", 0.3, 0.35)
    _refused(checks.declared_bound, "t_max", math.nan, 0.35)
    with pytest.raises(ValueError, match="at least its own bound 0.35"):
        checks.declared_bound("t_max", 0.3, 0.35)


def test_count():
    assert checks.count("n", 3) == 3 and type(checks.count("n", np.int32(2))) is int
    assert checks.count("n", 0, minimum=0) == 0
    for value in (0, -1, 2.0, True, "3", None):
        _refused(checks.count, "n", value)


def test_vector():
    np.testing.assert_array_equal(checks.vector("q", [1, 2]), [1.0, 2.0])
    assert checks.vector("theta", (1, 2, 3), 3).dtype == np.float64
    for value in ([1.0], [1.0, math.nan], "ab", [[1.0, 2.0]], 1.0):
        _refused(checks.vector, "q", value)


def test_broadcast_and_signed_vectors():
    np.testing.assert_array_equal(checks.broadcast_vector("bias", 0.5), [0.5, 0.5])
    np.testing.assert_array_equal(checks.broadcast_vector("bias", [1, 2]), [1.0, 2.0])
    np.testing.assert_array_equal(checks.broadcast_vector("bias", [3.0]), [3.0, 3.0])
    for value in ([1, 2, 3], math.inf, "x"):
        _refused(checks.broadcast_vector, "bias", value)
    np.testing.assert_array_equal(checks.positive_vector("b", (3.0, 1.0)), [3.0, 1.0])
    np.testing.assert_array_equal(checks.nonnegative_vector("K_w", (0.0, 1.0)), [0.0, 1.0])
    np.testing.assert_array_equal(checks.nonnegative_vector("std", 0, broadcast=True), [0, 0])
    for value in ((0.0, 1.0), (-1.0, 1.0), 1.0, (1.0, math.inf)):
        _refused(checks.positive_vector, "b", value)
    for value in ((-1e-9, 1.0), -1, [1.0, 2.0, 3.0]):
        _refused(checks.nonnegative_vector, "std", value, broadcast=True)


def test_finite_array():
    out = checks.finite_array("center", [1, 2, 3])
    np.testing.assert_array_equal(out, [1.0, 2.0, 3.0])
    source = np.array([1.0, 2.0])
    assert checks.finite_array("center", source) is not source  # a copy
    assert checks.finite_array("period", 4).shape == ()
    for value in ([[1.0]], [1.0, math.nan], "ab"):
        _refused(checks.finite_array, "center", value)


def test_boolean():
    assert checks.boolean("wall", True) is True and checks.boolean("wall", np.bool_(0)) is False
    for value in (0, 1, "yes", None):
        _refused(checks.boolean, "random_phase", value)


def test_choice():
    assert checks.choice("mode", "hold", ("drop", "hold")) == "hold"
    for value in ("pause", 3, None):
        _refused(checks.choice, "mode", value, ("drop", "hold"))
    with pytest.raises(ValueError, match=re.escape("['drop', 'hold']")):
        checks.choice("mode", "pause", ("drop", "hold"))


def test_keys():
    spec = {"Kp": 1.0}
    assert checks.keys("gains", spec, ["Kp", "Kd"]) is spec
    with pytest.raises(ValueError, match=r"unknown gains key\(s\) \['Kq'\], expected some of"):
        checks.keys("gains", {"Kq": 1, "Kp": 2}, ["Kp", "Kd"])
    _refused(checks.keys, "gains", [("Kp", 1.0)], ["Kp"])


def test_gains_from_spec_names_unknown_keys_and_lists_the_known():
    from teleop_gym.control import Gains, make_controller

    assert isinstance(Gains.from_spec(None), Gains)
    np.testing.assert_array_equal(Gains.from_spec(None).Kp, Gains().Kp)
    gains = Gains(Kp=[8.0, 3.0])
    assert Gains.from_spec(gains) is gains
    np.testing.assert_array_equal(Gains.from_spec({"Kp": [8.0, 3.0]}).Kp, gains.Kp)
    with pytest.raises(ValueError, match=r"unknown gains key\(s\) \['Kq'\].*'Kp'.*'E_s'"):
        make_controller("pd", gains={"Kq": 1})
    with pytest.raises(ValueError, match="gains must be None, a Gains or a dict"):
        Gains.from_spec([1.0])


# --- one validator per concept: no module keeps a private copy -------------------------------

PRIVATE_VALIDATOR = re.compile(
    r"^_(positive|nonnegative|finite|probability|vector|choice|boolean|pair|at_least"
    r"|rate_bound|declared|check_dt|finite_number)(_\w+)?$"
)

# converted by the lead
NOT_YET_CONVERTED = {"env.py", "sim.py", "plant.py", "scenarios.py", "runner.py", "system.py"}


def _modules() -> list[Path]:
    files = sorted(PACKAGE.glob("*.py")) + sorted((PACKAGE / "control").glob("*.py"))
    return [f for f in files if f.name != "checks.py"]


def test_no_module_defines_its_own_validators():
    found = []
    for path in _modules():
        if path.parent == PACKAGE and path.name in NOT_YET_CONVERTED:
            continue
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if PRIVATE_VALIDATOR.match(node.name):
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name}")
    assert not found, f"use teleop_gym.checks instead of: {found}"


def test_the_scan_sees_the_modules():
    names = {p.name for p in _modules()}
    assert {"channel.py", "faults.py", "stability.py", "couplings.py", "gains.py"} <= names
