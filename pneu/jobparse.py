"""The job file's points arrays parsed in one compiled pass (pneu.job's fast path for big jobs).

A job's size is its points: a 2 M-point job is ~50 MB of ``[x, y, z]`` triples. Through json.loads every
coordinate becomes a Python float inside a Python list, checked one by one: ~14 s and ~600 MB for 2 M
points. :func:`parse_points` reads one ``"points"`` array straight from the file's bytes into a float64
array, checking the JSON grammar as it goes (RFC 8259 number syntax, exactly three numbers per point,
JSON whitespace), and gives up (returns -1) on anything else, which then takes the full JSON parse and its
messages.

Exactness: a number is converted only on Clinger's fast path: a decimal mantissa m < 2^53 and a power of
ten |e| <= 22 are both exact doubles, so one IEEE multiplication or division rounds m * 10^e correctly,
to the same double as Python's float() (W. D. Clinger, "How to read floating point numbers accurately",
PLDI 1990). Planner and slicer jobs write at most 9 decimals (pneu.job.Job.to_dict), well inside it; a
valid number outside it (17 significant digits, a huge exponent) is handed back for Python's float(). An integer token is an int in JSON (json.loads("-0") is 0), so ``-0`` reads as
0.0; ``-0.0`` as -0.0.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_POW10 = np.array([10.0 ** k for k in range(23)])  # exact doubles up to 1e22
_MAX_MANTISSA = 1 << 53
_MAX_DIGITS = 19  # an int64 holds any 18 decimal digits

_LBRACKET, _RBRACKET, _COMMA = 91, 93, 44
_MINUS, _PLUS, _DOT, _ZERO, _NINE = 45, 43, 46, 48, 57


@njit(cache=True, inline="always")
def _skip_ws(buf, i):
    n = buf.size
    while i < n and (buf[i] == 32 or buf[i] == 9 or buf[i] == 10 or buf[i] == 13):
        i += 1
    return i


@njit(cache=True, inline="always")
def _digits(buf, i, m, count):
    """Decimal digits from ``i`` folded into mantissa ``m``; returns (m, digits read, next index)."""
    n = buf.size
    k = 0
    while i < n and _ZERO <= buf[i] <= _NINE:
        if count + k < _MAX_DIGITS:
            m = m * 10 + (buf[i] - _ZERO)
        k += 1
        i += 1
    return m, k, i


_BAD, _EXACT, _PYTHON = 0, 1, 2  # outside the grammar; converted here; valid, but float() must convert it


@njit(cache=True)
def _number(buf, i):
    """One JSON number at ``i``: (status, value, next index)."""
    n = buf.size
    neg = i < n and buf[i] == _MINUS
    if neg:
        i += 1
    if i >= n or not (_ZERO <= buf[i] <= _NINE):
        return _BAD, 0.0, i
    m = 0
    if buf[i] == _ZERO:
        i += 1
        sig = 0
        if i < n and _ZERO <= buf[i] <= _NINE:
            return _BAD, 0.0, i  # a leading zero
    else:
        m, sig, i = _digits(buf, i, 0, 0)
    frac = 0
    is_int = True
    if i < n and buf[i] == _DOT:
        is_int = False
        i += 1
        start = i
        while i < n and _ZERO <= buf[i] <= _NINE:
            if sig < _MAX_DIGITS:
                m = m * 10 + (buf[i] - _ZERO)
                frac += 1
                if m > 0:
                    sig += 1
            else:
                sig += 1
            i += 1
        if i == start:
            return _BAD, 0.0, i
    exp = 0
    if i < n and (buf[i] == 101 or buf[i] == 69):  # e, E
        is_int = False
        i += 1
        eneg = False
        if i < n and (buf[i] == _MINUS or buf[i] == _PLUS):
            eneg = buf[i] == _MINUS
            i += 1
        exp, k_exp, i = _digits(buf, i, 0, 0)
        if k_exp == 0:
            return _BAD, 0.0, i
        if k_exp > 4:
            return _PYTHON, 0.0, i
        if eneg:
            exp = -exp
    if sig >= _MAX_DIGITS or m >= _MAX_MANTISSA:
        return _PYTHON, 0.0, i
    e10 = exp - frac
    if m == 0:
        value = 0.0
    elif e10 == 0:
        value = float(m)
    elif 0 < e10 <= 22:
        value = float(m) * _POW10[e10]
    elif -22 <= e10 < 0:
        value = float(m) / _POW10[-e10]
    else:
        return _PYTHON, 0.0, i
    if neg and not (is_int and m == 0):
        value = -value
    return _EXACT, value, i


@njit(cache=True)
def parse_points(buf, start, out, slow):
    """The array of [x, y, z] triples whose '[' is at ``buf[start]`` into ``out`` (rows >= its points).
    Numbers valid in JSON but outside the fast path are left to the caller: ``slow`` rows get (flat index
    into ``out``, token start, token end). Returns (points, index after the closing ']', slow rows used),
    or points = -1 where it gave up."""
    n = buf.size
    cap = out.shape[0]
    i = start
    n_slow = 0
    if i >= n or buf[i] != _LBRACKET:
        return -1, i, n_slow
    i += 1
    count = 0
    while True:
        i = _skip_ws(buf, i)
        if i >= n or buf[i] != _LBRACKET or count >= cap:
            return -1, i, n_slow
        i += 1
        for c in range(3):
            i = _skip_ws(buf, i)
            token = i
            status, value, i = _number(buf, i)
            if status == _BAD:
                return -1, i, n_slow
            if status == _PYTHON:
                if n_slow >= slow.shape[0]:
                    return -1, i, n_slow
                slow[n_slow, 0] = count * 3 + c
                slow[n_slow, 1] = token
                slow[n_slow, 2] = i
                n_slow += 1
            out[count, c] = value
            i = _skip_ws(buf, i)
            if c < 2:
                if i >= n or buf[i] != _COMMA:
                    return -1, i, n_slow
                i += 1
        if i >= n or buf[i] != _RBRACKET:
            return -1, i, n_slow
        i += 1
        count += 1
        i = _skip_ws(buf, i)
        if i < n and buf[i] == _COMMA:
            i += 1
            continue
        if i < n and buf[i] == _RBRACKET:
            return count, i + 1, n_slow
        return -1, i, n_slow
