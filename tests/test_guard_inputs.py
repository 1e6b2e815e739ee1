"""Inputs (issue 26, class 4): complex, non-numeric and ragged input is refused by name.

Every learned operator and the solvers and checks they call take array-like input. The
property: a correct answer, or a ``ValueError`` naming the argument, never a silently dropped
imaginary part or a raw NumPy error.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nobackstep_tutorial as nb
from nobackstep_tutorial import resources
from nobackstep_tutorial.validation import as_real_array

pytestmark = pytest.mark.skipif(
    resources.checkout_data_dir() is None and not resources.data_dir().is_dir(),
    reason="needs the shipped operators",
)

OPERATORS = ("beta_to_k", "f_to_k", "lambda_to_k", "feedback_law")
_loaded: dict[str, nb.LearnedOperator] = {}


def operator(name: str) -> nb.LearnedOperator:
    if name not in _loaded:
        _loaded[name] = nb.load_pretrained(name)
    return _loaded[name]


def good_input(name: str) -> tuple[np.ndarray, ...]:
    op = operator(name)
    n = op.x.size
    if name == "f_to_k":
        return (np.zeros((n, n)),)
    if name == "feedback_law":
        return (np.zeros(n), np.zeros(n))
    if name == "lambda_to_k":
        return (np.full(n, 5.0),)
    return (np.zeros(n),)


BAD = {
    "complex": lambda a: a + 1e-3j,
    "dict": lambda a: {"beta": a},
    "string": lambda a: "1.0",
    "ragged": lambda a: [list(a[:3]), list(a[:2])],
    "none": lambda a: None,
    "object-complex": lambda a: np.array([*a[:-1], 1j], dtype=object),
    "strings-array": lambda a: a.astype(str),
}


@pytest.mark.parametrize("name", OPERATORS)
@pytest.mark.parametrize("bad", sorted(BAD))
def test_every_operator_refuses_bad_input_by_name(name: str, bad: str) -> None:
    inputs = list(good_input(name))
    argument = {"f_to_k": "f", "lambda_to_k": "lam"}.get(name, "beta")
    inputs[0] = BAD[bad](inputs[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning, no silent conversion
        with pytest.raises(ValueError, match=rf"\b{argument}\b"):
            operator(name)(*inputs)


def test_the_second_input_is_named_too() -> None:
    beta, u = good_input("feedback_law")
    with pytest.raises(ValueError, match=r"\bu must be real"):
        operator("feedback_law")(beta, u + 1j)
    with pytest.raises(ValueError, match=r"\bg must be real"):
        operator("f_to_k")(good_input("f_to_k")[0], np.zeros(101) + 1j)


def test_checks_and_solvers_refuse_complex_input() -> None:
    x = np.linspace(0, 1, 21)
    with pytest.raises(ValueError, match="kernel_hat must be real"):
        nb.check_kernels(np.zeros(21), np.zeros(21) + 1j, x)
    with pytest.raises(ValueError, match="beta must be real"):
        nb.check_kernels(np.zeros(21) + 1j, np.zeros(21), x)
    with pytest.raises(ValueError, match="lam must be"):
        nb.rd_kernel_constant({"lam": 1.0}, x)


finite = st.floats(-1e3, 1e3, allow_nan=False)
values = st.one_of(
    finite,
    st.complex_numbers(max_magnitude=1e3, allow_nan=False, allow_infinity=False),
    st.text(max_size=3),
    st.none(),
    st.booleans(),
    st.floats(),
)
nested = st.recursive(values, lambda c: st.lists(c, max_size=4), max_leaves=12)


@settings(max_examples=60, deadline=None)
@given(value=nested)
def test_as_real_array_converts_or_names_the_argument(value) -> None:
    try:
        array = as_real_array(value, "arg")
    except ValueError as error:
        assert "arg" in str(error)
    else:
        assert array.dtype == np.float64
        assert np.array_equal(array, np.asarray(value, dtype=np.float64), equal_nan=True)
        assert not np.iscomplexobj(np.asarray(value, dtype=object))


@settings(max_examples=25, deadline=None)
@given(
    name=st.sampled_from(OPERATORS),
    scale=st.sampled_from([0.0, 1e-300, 1.0, 1e3, 1e40, float("nan"), float("inf")]),
    shape=st.sampled_from(["single", "batch", "short", "3d"]),
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.float16]),
)
def test_an_operator_answers_or_names_the_argument(name, scale, shape, dtype) -> None:
    op = operator(name)
    first, *rest = good_input(name)
    with np.errstate(all="ignore"):
        data = (np.ones_like(first) * scale).astype(dtype)
    if shape == "batch":
        data, rest = np.stack([data, data]), [np.stack([r, r]) for r in rest]
    elif shape == "short":
        data = data[..., :-1]
    elif shape == "3d":
        data = data[None, None]
    argument = {"f_to_k": "f", "lambda_to_k": "lam"}.get(name, "beta")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # out-of-distribution and untrusted answers warn
        try:
            answer = op(data, *rest, policy="warn")
        except ValueError as error:
            assert argument in str(error) or "the network's answer" in str(error)
            return
    assert np.all(np.isfinite(answer))


grids = st.sampled_from(
    [
        np.linspace(0, 1, 21),
        np.linspace(0, 1, 4),
        np.linspace(0, 2, 21),
        np.r_[0.0, np.sort(np.random.default_rng(0).uniform(0, 1, 19)), 1.0],
        np.linspace(0, 1, 21) + 0j,
        np.linspace(0, 1, 21)[::-1],
        "0 to 1",
        None,
        np.full(21, np.nan),
    ]
)
coefficients = st.sampled_from(["ok", "nan", "complex", "short", "huge", "dict", "3d"])


def coefficient(kind: str, shape: tuple[int, ...]):
    base = np.ones(shape)
    return {
        "ok": base,
        "nan": base * np.nan,
        "complex": base + 1j,
        "short": base[..., :-1],
        "huge": base * 1e200,
        "dict": {"values": base},
        "3d": base[None, None, None],
    }[kind]


@settings(max_examples=40, deadline=None)
@given(
    x=grids,
    kind=coefficients,
    solver=st.sampled_from(["rd", "pide", "check", "kernel"]),
)
def test_the_solvers_answer_or_name_the_argument(x, kind, solver) -> None:
    n = 21
    calls = {
        "rd": (lambda: nb.solve_rd_kernel(coefficient(kind, (n,)), x), ("lam", "x")),
        "pide": (lambda: nb.solve_pide_kernel(coefficient(kind, (n, n)), x), ("f", "x")),
        "check": (
            lambda: nb.check_kernels(coefficient(kind, (n,)), np.zeros(n), x),
            ("beta", "kernel_hat", "x"),
        ),
        "kernel": (lambda: nb.solve_kernel(coefficient(kind, (n,)), x), ("beta", "x")),
    }
    run, names = calls[solver]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # under-resolved answers warn; the property is below
        try:
            answer = run()
        except ValueError as error:
            text = str(error)
            assert any(name in text for name in (*names, "grid", "float64", "range")), text
            return
    values = answer.residual_l1 if solver == "check" else answer
    assert np.all(np.isfinite(values))
    assert kind == "ok" and isinstance(x, np.ndarray) and x.size == n
