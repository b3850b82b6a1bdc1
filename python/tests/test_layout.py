"""One layout, checked on both sides: every ``ctypes`` class and every numpy dtype of
``echelon.messages`` against ``shared/messages/layout.json``, which the Rust side generates from its
``#[repr(C)]`` structs (``shared/messages/src/layout.rs``; a Rust test fails when the file and the
structs differ). Type name with its version, size, alignment, and every field's name, order,
offset, size, element type and count."""

from __future__ import annotations

import ctypes
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from echelon import messages as m

LAYOUT = Path(
    os.environ.get("ECHELON_LAYOUT_JSON")
    or Path(__file__).resolve().parents[2] / "shared" / "messages" / "layout.json"
)

# layout.json's element names -> (ctypes type, numpy dtype)
ELEMENTS = {
    "u8": (ctypes.c_uint8, np.dtype("u1")),
    "u32": (ctypes.c_uint32, np.dtype("<u4")),
    "u64": (ctypes.c_uint64, np.dtype("<u8")),
    "f64": (ctypes.c_double, np.dtype("<f8")),
}


def _rust():
    return json.loads(LAYOUT.read_text())


RUST = _rust()
TYPES = {t["kind"]: t for t in RUST["types"]}


def test_the_file_is_the_rust_generated_one_and_every_payload_has_a_class():
    assert RUST["format"] == 1
    assert set(TYPES) == set(m.MESSAGE_OF_KIND) == set(m.KINDS)
    assert [t["type_name"] for t in RUST["types"]] == [c.TYPE_NAME for c in m.MESSAGES]


def check_class(cls, rust):
    """Asserts that ctypes class ``cls`` has the layout ``rust`` (one entry of the file)."""
    assert cls.KIND == rust["kind"]
    assert cls.TYPE_NAME == rust["type_name"], "type name or its .vN differs"
    assert cls.type_name() == rust["type_name"]
    assert ctypes.sizeof(cls) == rust["size"]
    assert ctypes.alignment(cls) == rust["align"]
    names = [name for name, _t in cls._fields_]
    assert names == [f["name"] for f in rust["fields"]], "fields or their order differ"
    for f in rust["fields"]:
        where = f"{cls.__name__}.{f['name']}"
        descr = getattr(cls, f["name"])
        assert descr.offset == f["offset"], where
        assert descr.size == f["size"], where
        ctype = dict(cls._fields_)[f["name"]]
        if hasattr(ctype, "_length_"):
            element, count = ctype._type_, ctype._length_
        else:
            element, count = ctype, 1
        assert count == f["count"], where
        assert element is ELEMENTS[f["element"]][0] or (
            ctypes.sizeof(element) == ctypes.sizeof(ELEMENTS[f["element"]][0])
            and element._type_ == ELEMENTS[f["element"]][0]._type_
        ), f"{where}: {element} is not {f['element']}"


def check_dtype(dt, rust):
    """Asserts that numpy dtype ``dt`` has the layout ``rust`` (one entry of the file)."""
    kind = rust["kind"]
    assert dt.itemsize == rust["size"]
    assert dt.alignment == rust["align"] and dt.isalignedstruct
    assert list(dt.names) == [f["name"] for f in rust["fields"]]
    for f in rust["fields"]:
        sub, offset = dt.fields[f["name"]][:2]
        where = f"DTYPES[{kind!r}][{f['name']!r}]"
        assert offset == f["offset"], where
        assert sub.itemsize == f["size"], where
        assert sub.base == ELEMENTS[f["element"]][1], where
        assert sub.shape == ((f["count"],) if f["count"] > 1 else ()), where


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_ctypes_class_matches_the_rust_layout(kind):
    check_class(m.MESSAGE_OF_KIND[kind], TYPES[kind])


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_numpy_dtype_matches_the_rust_layout(kind):
    check_dtype(m.DTYPES[kind], TYPES[kind])


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_a_message_and_its_array_row_share_bytes(kind):
    # Every field written through ctypes reads back through the dtype at the same place.
    cls, dt = m.MESSAGE_OF_KIND[kind], m.DTYPES[kind]
    msg = cls()
    for i, f in enumerate(TYPES[kind]["fields"]):
        value = (i + 1) * 1.5 if f["element"] == "f64" else i + 1
        setattr(msg, f["name"], [value] * f["count"] if f["count"] > 1 else value)
    row = np.frombuffer(msg.to_bytes(), dtype=dt)[0]
    for i, f in enumerate(TYPES[kind]["fields"]):
        want = (i + 1) * 1.5 if f["element"] == "f64" else i + 1
        assert np.all(row[f["name"]] == want), f["name"]


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_is_finite_looks_at_every_float_field_and_only_those(kind):
    cls = m.MESSAGE_OF_KIND[kind]
    for f in TYPES[kind]["fields"]:
        for i in range(f["count"]):
            msg = cls()
            if f["element"] == "f64":
                for bad in (math.nan, math.inf, -math.inf):
                    arr = getattr(msg, f["name"])
                    if f["count"] > 1:
                        arr[i] = bad
                    else:
                        setattr(msg, f["name"], bad)
                    assert not msg.is_finite(), f"{f['name']}[{i}] = {bad}"
            else:
                top = (1 << (8 * f["size"] // f["count"])) - 1
                if f["count"] > 1:
                    getattr(msg, f["name"])[i] = top
                else:
                    setattr(msg, f["name"], top)
                assert msg.is_finite(), f["name"]


def test_enums_and_flags_have_the_rust_values():
    enums = RUST["enums"]
    for name, py in (
        ("BrainState", m.BrainState),
        ("Role", m.Role),
        ("CommandMode", m.CommandMode),
        ("TruthFlag", m.TruthFlag),
    ):
        assert {e.name: int(e.value) for e in py} == enums[name], name


def test_the_checks_catch_a_python_side_that_drifted_alone():
    # A pose whose last two bytes swapped places (same size: only the offsets tell), a pose
    # named v2 with the v1 layout, and dtypes with one offset or one element type changed.
    pose = TYPES["pose"]
    fields = [(n, t) for n, t in m.Pose._fields_ if n != "tracked"]
    fields.insert(fields.index(("rates_valid", ctypes.c_uint8)) + 1, ("tracked", ctypes.c_uint8))

    def pose_class(fields, type_name):
        body = {"_fields_": fields, "TYPE_NAME": type_name, "KIND": "pose"}
        return type("Pose", (m.Message,), body)

    for cls in (
        pose_class(fields, m.Pose.TYPE_NAME),
        pose_class(m.Pose._fields_, "echelon::Pose.v2"),
    ):
        with pytest.raises(AssertionError):
            check_class(cls, pose)
    d = m.DTYPES["pose"]
    names = list(d.names)
    spec = {
        "names": names,
        "formats": [d.fields[n][0] for n in names],
        "offsets": [d.fields[n][1] for n in names],
        "itemsize": d.itemsize,
    }
    moved = dict(spec, offsets=spec["offsets"][:-2] + spec["offsets"][-1:-3:-1])
    f4 = np.dtype(("<f4", (6,)))
    retyped = dict(
        spec, formats=[f4 if n == "velocity_ned_mps" else f for n, f in zip(names, spec["formats"])]
    )
    for bad in (moved, retyped):
        with pytest.raises(AssertionError):
            check_dtype(np.dtype(bad), pose)
