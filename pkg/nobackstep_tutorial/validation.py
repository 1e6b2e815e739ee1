"""Guards for the numerics: real inputs, counts, and requests too large to serve.

Every public function of the numerics checks its arguments here before it allocates or
computes anything, so that a bad argument gives a ``ValueError`` that names it instead of a
``TypeError`` from deep inside NumPy, a silently discarded imaginary part, a NaN, or a
request for more memory than the machine has. It also defines the warnings that the
numerics emit when they return an answer that the grid cannot be trusted to resolve.

The memory limit :data:`MAX_ARRAY_BYTES` (default 2 GiB, or ``$NOBACKSTEP_MAX_BYTES``) is
checked before every allocation whose size a caller controls (the number of time steps of a
simulation, of series terms, of random functions, of scanned frequencies).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import numbers
import os
import warnings
from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def _byte_limit() -> int:
    configured = os.environ.get("NOBACKSTEP_MAX_BYTES", "")
    try:
        value = int(float(configured)) if configured else 2 * 2**30
    except ValueError:
        value = 2 * 2**30
    return max(value, 2**20)


MAX_ARRAY_BYTES: int = _byte_limit()
"""The largest array (in bytes) that a caller's arguments may make the package allocate."""

MAX_ITERATIONS = 100_000
"""The most terms, steps or modes a caller may ask a loop for (each one costs at least one
array operation: 100,000 of them take seconds to minutes here)."""


# The warning recorder of the current thread (or task): a list while one is active.
_RECORDER: contextvars.ContextVar[list[tuple[type[Warning], str]] | None] = contextvars.ContextVar(
    "nobackstep_warning_recorder", default=None
)


def warn(message: str, category: type[Warning], stacklevel: int = 1) -> None:
    """Emit a warning of the package, or record it where :func:`recording_warnings` is active.

    Recording never touches the global filters of ``warnings`` (which
    ``warnings.catch_warnings`` replaces for the whole process, so that two threads using it
    at once leave them broken): the recorder is a context variable, private to the thread.
    ``stacklevel`` counts from the caller of this function, as for ``warnings.warn``.
    """
    recorder = _RECORDER.get()
    if recorder is not None:
        recorder.append((category, str(message)))
        return
    warnings.warn(message, category, stacklevel=stacklevel + 1)


@contextlib.contextmanager
def recording_warnings() -> Iterator[list[tuple[type[Warning], str]]]:
    """Collect the package's warnings (:func:`warn`) of this thread as ``(category, message)``.

    Thread-safe: other threads, and warnings issued by other code, are not affected.
    """
    record: list[tuple[type[Warning], str]] = []
    token = _RECORDER.set(record)
    try:
        yield record
    finally:
        _RECORDER.reset(token)


class UnderResolvedWarning(UserWarning):
    """The grid is too coarse for the answer to be accurate (the answer is still returned)."""


class RoundoffWarning(UserWarning):
    """Rounding errors of float64 arithmetic dominate the answer (it is still returned)."""


def as_real_array(value: ArrayLike, name: str) -> FloatArray:
    """``value`` as a float64 array, refusing complex numbers and non-numeric objects.

    Parameters
    ----------
    value : array_like
        Anything NumPy converts to an array of real numbers.
    name : str
        The argument's name, used in the error message.

    Returns
    -------
    ndarray of float64

    Raises
    ------
    ValueError
        For complex values (their imaginary part would be discarded silently) and for objects
        that are not real numbers (``None``, strings, dicts, ragged lists).
    """
    if value is None or isinstance(value, str | bytes | dict | set):
        raise ValueError(f"{name} must be an array of real numbers, got {_describe(value)}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as error:  # ragged nesting, objects NumPy cannot hold
        message = f"{name} must be an array of real numbers, got {_describe(value)}"
        raise ValueError(message) from error
    if raw.dtype.kind == "c" or (
        raw.dtype.kind == "O" and any(isinstance(v, complex) for v in raw.flat)
    ):
        raise ValueError(f"{name} must be real, got complex values")
    if raw.dtype.kind not in "biuf" and raw.dtype.kind != "O":
        raise ValueError(
            f"{name} must be an array of real numbers, got an array of dtype {raw.dtype}"
        )
    try:
        array = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError) as error:
        message = f"{name} must be an array of real numbers, got {_describe(value)}"
        raise ValueError(message) from error
    return array


def real_number(
    value: object,
    name: str,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    allow_infinite: bool = False,
) -> float:
    """A real scalar argument as a ``float``, checked.

    Parameters
    ----------
    value : object
        A real number (Python or NumPy scalar, or a 0-d array); not ``bool``.
    name : str
        The argument's name, used in the error message.
    positive, nonnegative : bool
        Require ``value > 0`` or ``value >= 0``.
    allow_infinite : bool
        Accept ``inf`` and ``-inf`` (NaN is never accepted).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        For anything that is not one real number, NaN, an infinity (unless allowed), or a
        value of the wrong sign.
    """
    if isinstance(value, (bool, np.bool_)) or np.iscomplexobj(value):
        raise ValueError(f"{name} must be a real number, got {_describe(value)}")
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {_describe(value)}")
    number = float(value)
    if math.isnan(number) or (math.isinf(number) and not allow_infinite):
        raise ValueError(f"{name} must be a finite real number, got {number}")
    if positive and not number > 0:
        raise ValueError(f"{name} must be positive, got {number}")
    if nonnegative and not number >= 0:
        raise ValueError(f"{name} must be non-negative, got {number}")
    return number


def whole_number(value: object, name: str, *, minimum: int = 1, maximum: int | None = None) -> int:
    """A count argument as an ``int``: a whole number (``1e3`` is fine), at least ``minimum``.

    Raises
    ------
    ValueError
        For ``bool``, non-numbers, non-integral or non-finite values and values below
        ``minimum`` or above ``maximum``.
    """
    number = real_number(value, name) if not isinstance(value, numbers.Integral) else value
    if isinstance(value, (bool, np.bool_)) or int(number) != number:
        raise ValueError(f"{name} must be a whole number, got {_describe(value)}")
    count = int(number)
    if count < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {count}")
    if maximum is not None and count > maximum:
        raise ValueError(f"{name} = {count:,} is more than the {maximum:,} allowed")
    return count


def check_allocation(shape: Sequence[int], what: str, advice: str, itemsize: int = 8) -> None:
    """Refuse to allocate an array of ``shape`` when it exceeds :data:`MAX_ARRAY_BYTES`.

    Parameters
    ----------
    shape : sequence of int
        The array's shape.
    what : str
        What the array holds and why it is that large (for the message).
    advice : str
        What the caller can change.
    itemsize : int
        Bytes per element (8 for float64, 16 for complex128).

    Raises
    ------
    ValueError
        Naming the memory the request would need and the limit.
    """
    size = itemsize * math.prod(int(s) for s in shape)
    if size > MAX_ARRAY_BYTES:
        dims = " x ".join(f"{int(s):,}" for s in shape)
        raise ValueError(
            f"{what} would need {dims} values = {format_bytes(size)}, above the limit of "
            f"{format_bytes(MAX_ARRAY_BYTES)} (nobackstep_tutorial.validation.MAX_ARRAY_BYTES, "
            f"or $NOBACKSTEP_MAX_BYTES): {advice}"
        )


def format_bytes(size: float) -> str:
    """``1.5 GiB`` and the like."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if size < 1024 or unit == "PiB":
            return f"{size:.3g} {unit}"
        size /= 1024
    return f"{size:.3g} PiB"  # pragma: no cover - the loop always returns


def _describe(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"
