"""The bus messages' field checks (swarm/_fields.py) at their edges, each check on its own:
what is accepted (and normalised to), what is refused, and the field and expectation the
ProtocolError names. The mutation run of scripts/mutants.sh swarm/_fields.py is aimed here
(docs/testing.md)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from swarm import _fields as F
from swarm._fields import ProtocolError

MT = "Msg"


def refused(check, value, *args, field="f", **kw) -> ProtocolError:
    with pytest.raises(ProtocolError) as err:
        check(MT, field, value, *args, **kw)
    assert err.value.message_type == MT
    return err.value


# ----------------------------------------------------------------------------- errors

def test_protocol_error_text_reason_and_pickle():
    e = ProtocolError("AgentPose", "position[1]", "a finite float", float("nan"))
    assert str(e) == "AgentPose.position[1]: a finite float, got nan"
    assert e.reason == "AgentPose.position" and e.message_type == "AgentPose"
    assert ProtocolError("W", "rows[12][0]", "x", 1).reason == "W.rows"
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and back.field == "position[1]"
    long = ProtocolError("M", "f", "x", list(range(100)))
    assert len(str(long)) < 80 and "..." in str(long)  # the value's repr is bounded
    assert isinstance(e, ValueError)


# ----------------------------------------------------------------------------- ints

@pytest.mark.parametrize("v,ok", [(0, True), (5, True), (np.int64(3), True), (np.uint8(2), True),
                                  (True, False), (np.bool_(True), False), (1.0, False), ("1", False), (None, False)])
def test_is_int(v, ok):
    assert F._is_int(v) is ok


def test_int_bounds_and_normalisation():
    lo, hi = F._INT64
    check = F._int()
    assert check(MT, "f", lo) == lo and check(MT, "f", hi) == hi
    assert type(check(MT, "f", np.int64(7))) is int
    assert refused(check, hi + 1).expected == f"an int >= {lo}"
    refused(check, lo - 1)
    c0 = F._int(0)
    assert c0(MT, "f", 0) == 0
    e = refused(c0, -1, field="step")
    assert e.field == "step" and e.expected == "an int >= 0" and e.value == -1
    assert F._int(3)(MT, "f", 3) == 3
    refused(F._int(3), 2)
    for bad in (True, 1.0, "1", None):
        refused(c0, bad)
    for check in (F._ID, F._STEP, F._T_NS):
        assert check(MT, "f", 0) == 0
        refused(check, -1)


# ----------------------------------------------------------------------------- floats

@pytest.mark.parametrize("v", [0.0, -2.5, 1e308, np.float64(0.5), np.float32(0.25), 3, np.int64(-4), 2**1022])
def test_real_accepts_finite_numbers_as_float(v):
    out = F._real(MT, "f", v)
    assert type(out) is float and out == float(v)


@pytest.mark.parametrize("v", [math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("inf"), 2**1023,
                               -(2**1023), "1.0", None, True, np.bool_(False), [1.0], 1 + 0j])
def test_real_refuses(v):
    e = refused(F._real, v)
    assert e.expected == "a finite float"


@pytest.mark.parametrize("fast", [True, False])  # float (the fast path) and np.float64 / int (the other)
def test_real_lower_bounds(fast):
    as_in = float if fast else np.float64
    assert F._real(MT, "f", as_in(0.0), 0.0) == 0.0  # >= lo: lo itself is in
    assert F._real(MT, "f", as_in(1e-300), 0.0, True) == 1e-300
    assert refused(F._real, as_in(-1e-300), 0.0).expected == "a finite float >= 0.0"
    assert refused(F._real, as_in(0.0), 0.0, True).expected == "a finite float > 0.0"
    assert refused(F._real, as_in(1.0), 2.0).expected == "a finite float >= 2.0"
    assert F._real(MT, "f", as_in(2.5), 2.0, True) == 2.5
    assert refused(F._real, 0, 0.0, True).expected == "a finite float > 0.0"  # an int at the bound
    assert F._real(MT, "f", 1, 0.0, True) == 1.0
    assert refused(F._real, as_in(math.nan), 0.0).expected == "a finite float"


def test_float_factory():
    assert F._float()(MT, "f", 2.0) == 2.0
    assert F._float(optional=True)(MT, "f", None) is None
    refused(F._float(), None)
    assert F._float(0.0, strict=True)(MT, "f", 0.5) == 0.5
    assert refused(F._float(0.0, strict=True), 0.0).expected == "a finite float > 0.0"
    assert refused(F._float(1.0), 0.5).expected == "a finite float >= 1.0"
    assert refused(F._float(1.0, optional=True), 0.5).expected == "a finite float >= 1.0"


# ----------------------------------------------------------------------------- sequences

def test_seq():
    assert F._seq(MT, "f", [1, 2]) == (1, 2)
    assert F._seq(MT, "f", (1,)) == (1,)
    out = F._seq(MT, "f", np.array([[1.0, 2.0]]))
    assert out == ([1.0, 2.0],) and isinstance(out, tuple)
    for bad in ("ab", {"a": 1}, 3, None, b"xy"):
        assert refused(F._seq, bad).expected == "a sequence"


def test_floats_dims_and_items():
    assert F._floats(MT, "f", [1.0, 2.0]) == (1.0, 2.0)
    out = F._floats(MT, "f", [1, np.float64(2.0)])
    assert out == (1.0, 2.0) and all(type(x) is float for x in out)
    assert F._floats(MT, "f", [1.0, 2.0, 3.0], dims=(2, 3)) == (1.0, 2.0, 3.0)
    e = refused(F._floats, [1.0], (2, 3))
    assert e.expected == "2 or 3 coordinates"
    assert refused(F._floats, [1.0] * 4, (2, 3)).expected == "2 or 3 coordinates"
    assert refused(F._floats, [1.0, 2.0], (3,)).expected == "3 coordinates"
    e = refused(F._floats, [1.0, math.nan], field="position")
    assert e.field == "position[1]" and e.expected == "a finite float"
    e = refused(F._floats, [math.inf, 1.0], field="position")
    assert e.field == "position[0]"
    assert refused(F._floats, [1.0, "x"], field="p").field == "p[1]"
    assert F._floats(MT, "f", []) == ()


def test_position_and_rows():
    assert F._position(MT, "p", (0.0, 1.0)) == (0.0, 1.0)
    refused(F._position, [0.0])
    assert F._rows(MT, "r", [[0.0, 1.0], [2.0, 3.0]]) == ((0.0, 1.0), (2.0, 3.0))
    assert F._rows(MT, "r", []) == ()
    e = refused(F._rows, [[0.0, 1.0], [2.0, 3.0, 4.0]], field="r")
    assert e.field == "r" and e.expected == "rows all of the same length (2 or 3)"
    e = refused(F._rows, [[0.0, 1.0], [2.0]], field="r")
    assert e.field == "r[1]" and e.expected == "2 or 3 coordinates"
    assert refused(F._rows, [[0.0, math.nan]], field="r").field == "r[0][1]"


def test_vectors():
    check = F._vectors(1, 2)
    assert check(MT, "v", [[1.0], [2.0]]) == ((1.0,), (2.0,))
    assert check(MT, "v", [[1.0, 2.0]]) == ((1.0, 2.0),)
    e = refused(check, [[1.0], [1.0, 2.0]], field="v")
    assert e.field == "v" and e.expected == "rows all of one length (1 or 2)"
    e = refused(check, [[1.0, 2.0, 3.0]], field="v")
    assert e.field == "v[0]" and e.expected == "1 or 2 coordinates"
    assert refused(check, [[math.nan]], field="v").field == "v[0][0]"


def test_optional_floats():
    check = F._optional_floats(0.0)
    assert check(MT, "o", [None, 0.0, 2]) == (None, 0.0, 2.0)
    e = refused(check, [0.0, None, -1.0], field="o")
    assert e.field == "o[2]" and e.expected == "a finite float >= 0.0"
    assert F._optional_floats()(MT, "o", [-5.0, None]) == (-5.0, None)
    assert refused(F._optional_floats(), [math.nan], field="o").field == "o[0]"


def test_bools_and_bool():
    assert F._bool(MT, "b", np.bool_(True)) is True and F._bool(MT, "b", False) is False
    for bad in (1, 0, "true", None, 1.0):
        assert refused(F._bool, bad).expected == "a bool"
    assert F._bools(MT, "b", [True, np.bool_(False)]) == (True, False)
    assert refused(F._bools, [True, 1], field="b").field == "b[1]"


def test_id_list():
    assert F._id_list(MT, "ids", [0, 3, np.int64(2)]) == (0, 3, 2)
    e = refused(F._id_list, [0, -1], field="ids")
    assert e.field == "ids[1]" and e.expected == "an int >= 0"
    assert refused(F._id_list, [True], field="ids").field == "ids[0]"


# ----------------------------------------------------------------------------- strings

def test_str_edges():
    assert F._str(MT, "s", "x") == "x"
    assert F._str(MT, "s", "y" * F._MAX_STR) == "y" * F._MAX_STR
    for bad in ("", "z" * (F._MAX_STR + 1), None, 3, b"x"):
        e = refused(F._str, bad)
        assert e.expected == f"a non-empty str of at most {F._MAX_STR} characters"


def test_choice():
    check = F._choice("a", "b")
    assert check(MT, "c", "a") == "a" and check(MT, "c", "b") == "b"
    for bad in ("c", "", None, 1, ["a"]):
        assert refused(check, bad).expected == "one of ('a', 'b')"


def test_pairs():
    check = F._pairs(F._float(0.0))
    assert check(MT, "p", [("x", 1.0), ["y", 2]]) == (("x", 1.0), ("y", 2.0))
    assert check(MT, "p", []) == ()
    e = refused(check, [("x", 1.0), ("y",)], field="p")
    assert e.field == "p[1]" and e.expected == "a (name, value) pair"
    assert refused(check, [("x", 1.0, 2.0)], field="p").expected == "a (name, value) pair"
    e = refused(check, [("", 1.0)], field="p")
    assert e.field == "p[0]" and "non-empty str" in e.expected
    e = refused(check, [("x", -1.0)], field="p")
    assert e.field == "p[0]" and e.expected == "a finite float >= 0.0"
    assert refused(check, ["xy"], field="p").expected == "a sequence"
    assert refused(check, 5, field="p").field == "p"


# ----------------------------------------------------------------------------- mutation survivors
# Literals, not the module's constants: a test that reads F._MAX_STR cannot see it change.

def test_int64_range_in_literals():
    check = F._int()
    assert check(MT, "f", -(2**63)) == -(2**63) and check(MT, "f", 2**63 - 1) == 2**63 - 1
    for bad in (-(2**63) - 1, 2**63, 2**64):
        assert refused(check, bad).expected == "an int >= -9223372036854775808"
    assert F._int(0)(MT, "f", 2**63 - 1) == 2**63 - 1
    refused(F._int(0), 2**63)


def test_str_limit_in_literals():
    assert F._str(MT, "s", "a" * 256) == "a" * 256
    assert refused(F._str, "a" * 257).expected == "a non-empty str of at most 256 characters"


def test_huge_ints_are_not_floats():
    for v in (2**1023, 2**1023 + 2**1000, 2**1024, -(2**1023) - 1, 10**400):
        assert refused(F._real, v).expected == "a finite float"
    assert F._real(MT, "f", 2**1023 - 2**970) == float(2**1023 - 2**970)


def test_offending_values_are_shown_bounded():
    import reprlib

    want = reprlib.Repr()
    want.maxlevel, want.maxstring, want.maxother, want.maxlist, want.maxtuple = 3, 60, 60, 6, 6
    for value in (list(range(100)), list(range(6)), list(range(7)), tuple(range(100)), tuple(range(6)),
                  tuple(range(7)), "s" * 100, "s" * 58, "s" * 59, b"b" * 100, b"b" * 56, b"b" * 57, b"b" * 58,
                  [[[[1]]]], [[[1]]], ((((1,),),),), {"k": [[[[2]]]]}):
        e = ProtocolError("M", "f", "x", value)
        assert str(e) == f"M.f: x, got {want.repr(value)}", value
    assert str(ProtocolError("M", "f", "x", list(range(100)))) == "M.f: x, got [0, 1, 2, 3, 4, 5, ...]"
    assert str(ProtocolError("M", "f", "x", [[[[1]]]])) == "M.f: x, got [[[[...]]]]"
