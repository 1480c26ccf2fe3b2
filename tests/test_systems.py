import dataclasses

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


def test_B_and_dt_are_keyword_only_as_in_python_control():
    A, C, B = np.diag([0.5, 0.9]), np.eye(2), np.ones((2, 1))
    with pytest.raises(TypeError, match="positional"):
        LTISystem(A, C, B)
    with pytest.raises(TypeError, match="positional"):
        LTISystem(A, C, None, 0.1)
    sys = LTISystem(A, C, B=B, dt=0.1)
    assert sys.n_inputs == 1 and sys.dt == 0.1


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


# --- python-control interop: to_statespace, from_statespace, as_system -----------------------

def test_to_statespace_round_trips_matrices_dt_and_names():
    control = pytest.importorskip("control")
    rng = np.random.default_rng(1)
    sys = LTISystem(rng.normal(size=(3, 3)), rng.normal(size=(2, 3)), B=rng.normal(size=(3, 1)),
                    dt=0.025, sensor_names=("px", "py"), state_names=("a", "b", "c"),
                    input_names=("thrust",))
    ss = sys.to_statespace()
    assert isinstance(ss, control.StateSpace) and ss.dt == 0.025
    for key in "ABC":
        np.testing.assert_array_equal(getattr(ss, key), getattr(sys, key))
    np.testing.assert_array_equal(ss.D, np.zeros((2, 1)))
    assert ss.output_labels == ["px", "py"] and ss.input_labels == ["thrust"]
    assert ss.state_labels == ["a", "b", "c"]
    back = LTISystem.from_statespace(ss)
    for key in ("A", "B", "C"):  # == of the dataclasses would compare arrays ambiguously
        np.testing.assert_array_equal(getattr(back, key), getattr(sys, key))
    assert (back.dt, back.sensor_names, back.state_names, back.input_names) == (
        sys.dt, sys.sensor_names, sys.state_names, sys.input_names)
    # python-control's own simulation of the StateSpace equals ours (same x(k+1), y(k))
    U = rng.normal(size=(6, 1))
    resp = control.forced_response(ss, T=np.arange(6) * 0.025, U=U.T, X0=np.zeros(3))
    np.testing.assert_allclose(resp.outputs.T, sys.forced_response(U), atol=1e-12)


def test_to_statespace_of_an_autonomous_system_and_unspecified_dt():
    pytest.importorskip("control")
    sys = LTISystem(np.diag([0.5, 0.9]), np.eye(2))
    ss = sys.to_statespace()
    assert ss.dt is True and ss.input_labels == ["none"]
    np.testing.assert_array_equal(ss.B, np.zeros((2, 1)))
    back = LTISystem.from_statespace(ss)
    assert back.dt is None and back.sensor_names == ("y0", "y1") and back.n_inputs == 1


def test_from_statespace_keeps_secest_default_names_for_control_defaults():
    control = pytest.importorskip("control")
    ss = control.ss(np.diag([0.5, 0.7]), [[1.0], [1.0]], [[1.0, 2.0]], 0, dt=0.1)
    assert ss.output_labels == ["y[0]"]
    sys = LTISystem.from_statespace(ss)
    assert sys.sensor_names == ("y0",) and sys.state_names == ("x0", "x1")
    assert sys.input_names == ("u0",)
    assert LTISystem.from_statespace(ss, sensor_names=["gps"]).sensor_names == ("gps",)


def test_to_statespace_without_python_control(monkeypatch):
    import sys as _sys

    monkeypatch.setitem(_sys.modules, "control", None)  # `import control` now fails
    with pytest.raises(ImportError, match=r"^LTISystem.to_statespace needs python-control: "
                       r"pip install 'secest\[control\]'$"):
        LTISystem(np.eye(1), np.eye(1)).to_statespace()


def test_as_system_accepts_systems_and_refuses_arrays():
    import types

    from secest.systems import as_system, is_system

    sys = LTISystem(np.diag([0.5, 0.9]), np.eye(2), B=np.ones((2, 1)))
    assert as_system(sys) is sys and is_system(sys)
    duck = types.SimpleNamespace(A=sys.A, B=sys.B, C=sys.C, D=np.zeros((2, 1)), dt=0.5)
    assert is_system(duck)
    got = as_system(duck)
    assert isinstance(got, LTISystem) and got.dt == 0.5
    np.testing.assert_array_equal(got.B, sys.B)
    assert not is_system(np.eye(2)) and not is_system([[1.0]])
    with pytest.raises(InputError, match=r"^plant must be an LTISystem or a python-control "
                       r"StateSpace; got ndarray$"):
        as_system(np.eye(2), "plant")
    with pytest.raises(InputError, match=r"^system must be an LTISystem or a python-control "
                       r"StateSpace; got tuple$"):
        as_system((np.eye(2), np.eye(2)))


def test_as_system_converts_a_control_statespace():
    control = pytest.importorskip("control")
    from secest.systems import as_system

    ss = control.ss(np.diag([0.5, 0.7]), [[1.0], [0.0]], [[1.0, 2.0]], 0, dt=0.1,
                    outputs=["alt"])
    sys = as_system(ss)
    assert sys.sensor_names == ("alt",) and sys.dt == 0.1
    with pytest.raises(InputError, match="ss must be discrete-time"):
        as_system(control.ss(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0))


def test_design_and_simulation_take_a_control_statespace_like_the_ltisystem():
    control = pytest.importorskip("control")
    from secest.design import lqr
    from secest.simulate import simulate_receiver

    rng = np.random.default_rng(4)
    sys = LTISystem(np.diag([1.02, 0.9, 0.7]), rng.normal(size=(2, 3)),
                    B=rng.normal(size=(3, 2)), dt=0.1)
    ss = sys.to_statespace()
    a, b = lqr(sys), lqr(ss)
    np.testing.assert_array_equal(a.G, b.G)
    # the gain sign: secest applies u = G x, python-control's dlqr returns K for u = -K x
    K, _, _ = control.dlqr(ss, np.eye(3), np.eye(2))
    np.testing.assert_allclose(a.G, -K, rtol=1e-6, atol=1e-9)
    x0 = rng.normal(size=3)
    t1 = simulate_receiver(sys, x0, 8, meas_cov=0.1, rng=5)
    t2 = simulate_receiver(ss, x0, 8, meas_cov=0.1, rng=5)
    np.testing.assert_array_equal(t1.measurements, t2.measurements)


def test_observability_refuses_to_overflow_and_skips_the_unused_power():
    # C A^T is not part of a T-step window: a (2-step) window of a huge A is still finite
    sys = LTISystem(np.diag([1e200, 0.5]), np.ones((3, 2)))
    Phi = sys.observability(2)
    np.testing.assert_array_equal(Phi[3:], [[1e200, 0.5]] * 3)
    with pytest.raises(InputError, match=r"^C A\^2 overflows float64 \(A's largest \|eigenvalue\| "
                       r"is 1e\+200\); expected a horizon=3 window whose outputs stay finite: "
                       r"rescale the model or shorten the window$"):
        sys.observability(3)
    with pytest.raises(InputError, match=r"^C A\^2 overflows float64"):
        secest.SecureDecoder(sys, horizon=5)


def test_names_are_plain_strings_from_any_iterable():
    A, C = np.diag([0.5, 0.9]), np.ones((2, 2))
    sys = LTISystem(A, C, sensor_names=np.array(["gps", "baro"]))
    assert sys.sensor_names == ("gps", "baro") and type(sys.sensor_names[0]) is str
    assert repr(sys.sensor_names) == "('gps', 'baro')"
    assert LTISystem(A, C, state_names=(s for s in "ab")).state_names == ("a", "b")
    with pytest.raises(InputError, match="^sensor_names must be a sequence of strings; got 3$"):
        LTISystem(A, C, sensor_names=3)


def _assert_same_result(a, b):
    """Two frozen results field by field (arrays exactly, the rest by ==)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=f.name)
        else:
            assert va == vb, f.name


@pytest.mark.parametrize("with_inputs", [True, False])
def test_decoders_and_filters_take_a_control_statespace_like_the_ltisystem(with_inputs):
    """SecureDecoder, StreamingDecoder, KalmanFilter and SecureKalmanFilter convert a
    python-control StateSpace through as_system: every answer equals the LTISystem's."""
    control = pytest.importorskip("control")
    from secest import KalmanFilter, SecureDecoder, SecureKalmanFilter, StreamingDecoder

    rng = np.random.default_rng(11)
    n, p, m, T, steps = 3, 6, 2, 5, 12
    A, C = np.diag([0.95, 0.8, 0.6]), rng.normal(size=(p, n))
    B = rng.normal(size=(n, m)) if with_inputs else np.zeros((n, 0))
    ss = control.ss(A, B, C, np.zeros((p, B.shape[1])), dt=0.05)
    sys = LTISystem(A, C, B=B if with_inputs else None, dt=0.05)
    Us = rng.normal(size=(steps, m)) if with_inputs else None
    Ys, x = np.empty((steps, p)), rng.normal(size=n)
    for k in range(steps):
        Ys[k] = C @ x + 0.01 * rng.normal(size=p)
        Ys[k, 1] += 40.0                              # one spoofed sensor throughout
        x = A @ x + (B @ Us[k] if with_inputs else 0.0)
    U = None if Us is None else Us[:T]
    _assert_same_result(SecureDecoder(sys, T).decode(Ys[:T], U),
                        SecureDecoder(ss, T).decode(Ys[:T], U))
    sa, sb = StreamingDecoder(sys, T), StreamingDecoder(ss, T)
    assert isinstance(sb.system, LTISystem) and sb.system.sensor_names == sys.sensor_names
    for k in range(steps):
        u = None if Us is None else Us[k]
        ra, rb = sa.update(Ys[k], u), sb.update(Ys[k], u)
        assert (ra is None) == (rb is None)
        if ra is not None:
            _assert_same_result(ra, rb)
    _assert_same_result(KalmanFilter(sys, 1e-4, 1e-4).filter(Ys, Us),
                        KalmanFilter(ss, 1e-4, 1e-4).filter(Ys, Us))
    a = SecureKalmanFilter(sys, 1e-4, 1e-4, T).filter(Ys, Us)
    _assert_same_result(a, SecureKalmanFilter(ss, 1e-4, 1e-4, T).filter(Ys, Us))
    assert a.flagged[T:, 1].all()                     # the answer compared is not a trivial one
