"""The job file's fast path (pneu.jobparse + pneu.job._split_points) reads exactly what the full JSON parse
reads: the same doubles, bit for bit, and the same refusal, with the same message, for a broken file."""

import json
import random

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.errors import JobError
from pneu.jobparse import parse_points


def _slow(text: str, max_points=None):
    """The reference: the full JSON parse (what every document took before the fast path)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise JobError(f"job: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    return jobmod.from_dict(doc, "job", max_points)


def _outcome(fn, text):
    try:
        job = fn(text)
    except JobError as exc:
        return ("error", str(exc))
    return ("ok", [(s.kind, s.points.tobytes()) for layer in job.layers for s in layer.segments])


def _doc(points_text: str, n_pad_layers: int = 45) -> str:
    """A grid-free job whose first segment's points are ``points_text``, padded past the fast path's size."""
    layers = [f'{{"z": -300.0, "segments": [{{"kind": "travel", "points": {points_text}}}]}}']
    for k in range(1, n_pad_layers + 1):
        pts = ", ".join(f"[{x:.3f}, {x / 2:.3f}, {-300 + k:.1f}]" for x in np.linspace(-20, 20, 60))
        layers.append(f'{{"z": {-300 + k:.1f}, "segments": [{{"kind": "travel", "points": [{pts}]}}]}}')
    text = '{"format": "pneu-job", "version": 1, "units": "mm", "name": "t", "layers": [' + ", ".join(layers) + "]}"
    assert len(text) > jobmod.FAST_MIN_BYTES
    return text


def _parse_one(token: str):
    buf = np.frombuffer(f"[[{token}, 0, 0]]".encode(), dtype=np.uint8)
    out = np.empty((2, 3))
    slow = np.empty((4, 3), dtype=np.int64)
    n, end, n_slow = parse_points(buf, 0, out, slow)
    return n, n_slow, out[0, 0]


NUMBERS = ["0", "-0", "-0.0", "0.0", "1", "-1", "1e5", "1E+5", "1e-5", "2.5e-3", "-300.0", "0.1", "0.3",
           "123.456789012", "-234.60000000000002", "9007199254740993", "123456789012345678901234",
           "2.2250738585072014e-308", "1.7976931348623157e308", "5e-324", "4.35", "1e22", "1e23", "8.5e-23",
           "0.000000000000000000000000001", "1.00000000000000000000001", "99999999999999999999e-5"]


@pytest.mark.parametrize("token", NUMBERS)
def test_every_number_reads_as_the_json_parse_reads_it(token):
    n, n_slow, value = _parse_one(token)
    assert n == 1
    expected = float(json.loads(token))
    if n_slow:  # valid, outside the exact fast path: the caller converts it with float()
        value = float(token)
    assert np.float64(value).tobytes() == np.float64(expected).tobytes(), (token, value, expected)


def test_random_doubles_round_trip_bit_for_bit():
    rng = random.Random(7)
    tokens = [repr(rng.uniform(-500, 500)) for _ in range(3000)] + [repr(round(rng.uniform(-500, 500), 9))
                                                                    for _ in range(3000)]
    body = "[" + ", ".join(f"[{a}, {b}, {c}]" for a, b, c in zip(tokens[0::3], tokens[1::3], tokens[2::3])) + "]"
    text = _doc(body)
    fast = jobmod.loads(text)
    assert _outcome(lambda t: fast, text) == _outcome(_slow, text)


@pytest.mark.parametrize("token", ["01", "1.", ".5", "+1", "1e", "--1", "1.2.3", "NaN", "Infinity", "-", "0x10",
                                   "1e+", "true", "null", '"1"'])
def test_what_json_refuses_the_fast_path_refuses_too(token):
    n, _, _ = _parse_one(token)
    assert n == -1
    text = _doc(f"[[{token}, 0, 0], [1, 2, 3]]")
    assert _outcome(jobmod.loads, text) == _outcome(_slow, text)
    assert _outcome(jobmod.loads, text)[0] == "error"


@pytest.mark.parametrize("body", ["[]", "[[1, 2]]", "[[1, 2, 3, 4]]", "[[1, 2, 3],]", "[[1, 2, 3] [4, 5, 6]]",
                                  "[[1, 2, 3]", "[[1, 2, 3], [true, 1, 2]]", "[[1, 2, 3], [[1, 2, 3]]]",
                                  "[[1, 2, 3], null]", "[[1e999, 2, 3]]", "[[1, 2, 3]\n,\t[4,5,6]\r]"])
def test_malformed_points_give_the_full_parse_message(body):
    text = _doc(body)
    assert _outcome(jobmod.loads, text) == _outcome(_slow, text)


def test_mutated_big_documents_read_as_the_full_parse_reads_them():
    """Random byte edits anywhere in a big document: same job or same message, never a traceback."""
    rng = random.Random(11)
    base = _doc("[[1.5, -2.25, -300.0], [2.5, -2.25, -300.0]]")
    alphabet = '0123456789.-+eE,[]{}": \n\tx\\'
    for _ in range(150):
        chars = list(base)
        for _ in range(rng.randint(1, 4)):
            pos = rng.randrange(len(chars))
            op = rng.random()
            if op < 0.4:
                chars[pos] = rng.choice(alphabet)
            elif op < 0.7:
                del chars[pos]
            else:
                chars.insert(pos, rng.choice(alphabet))
        text = "".join(chars)
        assert _outcome(jobmod.loads, text) == _outcome(_slow, text)


def test_a_points_key_outside_a_segment_takes_the_full_parse():
    text = _doc("[[1, 2, 3]]")
    text = text.replace('"name": "t"', '"name": "t", "stats": {"points": [[1, 2, 3]]}', 1)
    assert _outcome(jobmod.loads, text) == _outcome(_slow, text)


def test_the_fast_path_is_taken_for_a_big_job_and_honours_the_point_limit():
    text = _doc("[[1, 2, 3]]")
    skeleton, arrays = jobmod._split_points(text.encode())
    assert len(arrays) == 46 and len(skeleton) < len(text) / 10
    n = sum(len(a) for a in arrays)
    with pytest.raises(JobError, match="more than the configured maximum"):
        jobmod.loads(text, max_points=n - 1)
    assert jobmod.loads(text, max_points=n).point_count == n
