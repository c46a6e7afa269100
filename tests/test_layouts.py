"""envbake.layouts: the one description of the BVH's binary records. kernels/layouts.h is its table
byte for byte, the kernels read rows by those names only, and the rows Python writes by name hold
what the names say (against float64 formulas of their own)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from envbake import bvh as bvh_module
from envbake import layouts, runtime
from envbake.layouts import EXPANSION, LAYOUTS, PACKET, WIDE

KERNELS = ("sdf.cl", "bvh.cl")


def test_the_header_is_the_table():
    checked_in = (runtime.kernel_dir() / layouts.HEADER).read_text(encoding="utf-8")
    assert checked_in == layouts.header(), "kernels/layouts.h is stale: run python -m envbake.layouts"


def test_the_header_defines_every_row_once():
    defines = dict(re.findall(r"^#define (\w+) (\d+)", layouts.header(), re.MULTILINE))
    assert int(defines["LANES"]) == layouts.LANES == bvh_module.WIDTH
    for layout in LAYOUTS:
        prefix = layout.name.upper() + "_"
        assert int(defines[prefix + "RECORD"]) == layout.size
        rows = sorted(int(v) for k, v in defines.items() if k.startswith(prefix) and k != prefix + "RECORD")
        assert rows == list(range(layout.used))  # distinct, in order, no gaps
        assert layout.used <= layout.size


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda layout: layout.name)
def test_rows_and_slices_agree(layout):
    seen = []
    for field in layout.fields:
        rows = range(layout.size)[layout.rows(field.name)]
        names = [f"{field.name}_{p}" for p in field.parts] or [field.name]
        assert [layout.row(n) for n in names] == list(rows)
        seen += rows
    assert seen == list(range(layout.used))
    with pytest.raises(KeyError):
        layout.row("no such row")


def test_the_float64_rows_of_a_packet_come_first():
    # bvh._packets derives the rows before `real` in one float64 block and copies them at once
    assert PACKET.fields[-1].name == "real" and PACKET.row("real") == bvh_module.DERIVED == PACKET.used - 1


@pytest.mark.parametrize("name", KERNELS)
def test_kernels_read_rows_by_name(name):
    source = (runtime.kernel_dir() / name).read_text()
    assert '#include "layouts.h"' in source
    code = re.sub(r"/\*.*?\*/", "", source, flags=re.DOTALL)
    # a record pointer or record array indexed by a bare number
    assert not re.findall(r"\b(?:k|w|e|record|data)\[\d+\]", code)
    assert not re.findall(r"\b(?:NODE_FIELDS|PACKET_FIELDS|NODE_RECORD)\b", code)
    for macro in re.findall(r"^#define (\w+)", layouts.header(), re.MULTILINE):
        assert not re.search(rf"^\s*#\s*define\s+{macro}\b", code, re.MULTILINE), macro
    assert layouts.header() in runtime.load_source(name)  # what the device compiles


def test_named_rows_hold_what_they_name():
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(15, 3))
    faces = np.arange(15).reshape(5, 3)
    tree = bvh_module.build_bvh(vertices, faces)
    packet = tree.packets.reshape(-1, PACKET.size, layouts.LANES)
    assert len(packet) == 1  # five triangles: one packet, lanes 5.. repeat lane 4
    k = packet[0]
    lanes = np.concatenate([tree.order, np.full(3, tree.order[-1])])
    a, b, c = (vertices[faces[lanes, i]] for i in range(3))
    ab, ac, bc = b - a, c - a, c - b
    n = np.cross(ab, ac)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    expected = {"a": a, "ab": ab, "ac": ac, "bc": bc, "n": n, "m_ab": np.cross(n, ab), "m_bc": np.cross(n, bc),
                "m_ca": np.cross(n, a - c)}
    for name, value in expected.items():
        np.testing.assert_allclose(k[PACKET.rows(name)], value.T, rtol=1e-6, atol=1e-6, err_msg=name)
    for name, edge in (("inv_ab2", ab), ("inv_ac2", ac), ("inv_bc2", bc)):
        np.testing.assert_allclose(k[PACKET.row(name)], 1.0 / (edge * edge).sum(axis=1), rtol=1e-6, err_msg=name)
    np.testing.assert_allclose(k[PACKET.row("offset_bc")], (ab * np.cross(n, bc)).sum(axis=1), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(k[PACKET.row("offset_ca")], (ac * np.cross(n, a - c)).sum(axis=1), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(k[PACKET.row("real")], np.arange(layouts.LANES) < 5)
    # the wide root's lane 0 holds the packet: its box, its reference, its expansion
    wide = tree.wide.reshape(-1, WIDE.size, layouts.LANES)[0]
    corners = vertices[faces].reshape(-1, 3)
    np.testing.assert_array_equal(wide[WIDE.rows("lo"), 0], corners.min(axis=0).astype(np.float32))
    np.testing.assert_array_equal(wide[WIDE.rows("hi"), 0], corners.max(axis=0).astype(np.float32))
    assert wide[WIDE.row("ref"), 0].view(np.int32) == ~0
    assert (wide[WIDE.row("ref"), 1:].view(np.int32) == 0).all()  # empty lanes
    area = 0.5 * np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    expansion = tree.expansion.reshape(-1, EXPANSION.size, layouts.LANES)[0]
    np.testing.assert_allclose(expansion[EXPANSION.rows("area"), 0], area.sum(axis=0), rtol=1e-5, atol=1e-6)
