import numpy as np
import pytest

import secest
from secest import InputError, LTISystem


def test_arrays_are_validated_copied_and_readonly():
    A = np.diag([0.5, 0.9])
    sys = LTISystem(A, [[1.0, 0.0], [1.0, 1.0]], B=[[1.0], [0.0]], dt=0.1)
    assert sys.n_states == 2 and sys.n_sensors == 2 and sys.n_inputs == 1
    A[0, 0] = 7.0
    assert sys.A[0, 0] == 0.5
    for arr in (sys.A, sys.B, sys.C):
        with pytest.raises(ValueError, match="read-only"):
            arr[0, 0] = 1.0
    with pytest.raises(AttributeError):
        sys.A = A  # frozen
    assert sys.sensor_names == ("y0", "y1") and sys.input_names == ("u0",)


def test_observability_stacks_C_A_powers():
    rng = np.random.default_rng(0)
    A, C = rng.normal(size=(3, 3)), rng.normal(size=(2, 3))
    Phi = LTISystem(A, C).observability(4)
    expected = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(4)])
    np.testing.assert_allclose(Phi, expected, rtol=1e-12)


def test_forced_response_matches_simulation_and_batch():
    rng = np.random.default_rng(1)
    A, B, C = rng.normal(size=(3, 3)) * 0.5, rng.normal(size=(3, 2)), rng.normal(size=(4, 3))
    sys = LTISystem(A, C, B=B)
    U = rng.normal(size=(6, 2))
    x, ys = np.zeros(3), []
    for k in range(6):
        ys.append(C @ x)
        x = A @ x + B @ U[k]
    np.testing.assert_allclose(sys.forced_response(U), np.array(ys), atol=1e-12)
    Us = rng.normal(size=(3, 6, 2))
    batch = sys.forced_response_many(Us)
    for i in range(3):
        np.testing.assert_allclose(batch[i], sys.forced_response(Us[i]), atol=1e-12)


def test_with_sensors_by_name_and_index():
    sys = LTISystem(np.eye(2), np.eye(2), sensor_names=["a", "b"])
    sub = sys.with_sensors(["b"])
    assert sub.sensor_names == ("b",) and np.array_equal(sub.C, [[0.0, 1.0]])
    assert sys.with_sensors([0]).sensor_names == ("a",)
    with pytest.raises(InputError, match="unknown sensor 'c'"):
        sys.with_sensors(["c"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"A": np.ones((2, 3)), "C": np.ones((1, 2))},
         r"A must be a non-empty square matrix; got shape \(2, 3\)"),
        ({"A": np.ones(3), "C": np.ones((1, 3))}, r"A must be a 2-D array; got shape \(3,\)"),
        ({"A": np.eye(2), "C": np.ones((1, 3))}, r"C has 3 columns; expected n_states=2"),
        ({"A": np.eye(2), "C": np.ones((0, 2))}, "C must have at least one row"),
        ({"A": np.eye(2), "C": np.ones((1, 2)), "B": np.ones((3, 1))},
         "B has 3 rows; expected n_states=2"),
        ({"A": [[np.nan, 0], [0, 1]], "C": np.ones((1, 2))}, "A contains 1 non-finite entries"),
        ({"A": np.eye(2), "C": np.ones((1, 2)), "dt": -1},
         "dt must be a positive finite number; got -1"),
        ({"A": np.eye(2), "C": np.ones((1, 2)), "sensor_names": ["a", "b"]},
         "sensor_names has 2 names; expected 1"),
        ({"A": "abc", "C": np.ones((1, 2))}, "A must be a numeric array; got str"),
    ],
)
def test_bad_systems_are_rejected_with_clear_messages(kwargs, message):
    with pytest.raises(InputError, match=message):
        LTISystem(**kwargs)


def test_bad_forced_response_input():
    sys = LTISystem(np.eye(2), np.eye(2), B=np.ones((2, 1)))
    with pytest.raises(InputError, match="U has 2 columns; expected n_inputs=1"):
        sys.forced_response(np.ones((3, 2)))
    with pytest.raises(InputError, match="system has no input matrix B"):
        LTISystem(np.eye(2), np.eye(2)).forced_response(np.ones((3, 1)))
    with pytest.raises(InputError, match="horizon must be in"):
        sys.observability(0)


def test_from_statespace_when_control_is_installed():
    control = pytest.importorskip("control")
    ss = control.ss(np.diag([0.5, 0.7]), [[1.0], [1.0]], [[1.0, 2.0]], 0, dt=0.1)
    sys = LTISystem.from_statespace(ss)
    assert sys.dt == 0.1 and np.array_equal(sys.C, [[1.0, 2.0]])
    with pytest.raises(InputError, match="must be discrete-time"):
        LTISystem.from_statespace(control.ss(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0))


def test_from_statespace_rejects_other_objects():
    with pytest.raises(InputError, match="ss must be a python-control StateSpace; got int"):
        secest.LTISystem.from_statespace(3)


def test_every_system_raise_has_its_message():
    # one pytest.raises(match=...) per raise in systems.py and _validation.as_names
    import types

    from secest import InputError, LTISystem

    A, C = np.diag([0.5, 0.9]), np.ones((3, 2))
    with pytest.raises(InputError, match="sensor_names must be a sequence of strings; got"):
        LTISystem(A, C, sensor_names="abc")
    with pytest.raises(InputError, match=r"sensor_names has repeated names: \('a', 'a', 'b'\)"):
        LTISystem(A, C, sensor_names=("a", "a", "b"))
    sys = LTISystem(A, C, sensor_names=("a", "b", "c"))
    with pytest.raises(InputError, match="U was given but the system has no input matrix B"):
        sys.forced_response(np.zeros((3, 1)))
    with pytest.raises(InputError, match="rows names unknown sensor 'z'; known"):
        sys.with_sensors(["a", "z"])
    ss = types.SimpleNamespace(A=A, B=np.zeros((2, 1)), C=C, D=np.zeros((3, 1)), dt=0)
    with pytest.raises(InputError, match=r"ss must be discrete-time \(dt > 0 or True\); got dt=0"):
        LTISystem.from_statespace(ss)
    ss.dt, ss.D = 0.1, np.ones((3, 1))
    with pytest.raises(InputError, match="ss has a non-zero feedthrough D"):
        LTISystem.from_statespace(ss)
