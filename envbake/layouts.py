"""layouts: the binary records the BVH hands to the kernels, named once for Python and OpenCL.

Every record is a run of float8 rows, lane k of each row belonging to child (or triangle) k, so one
float8 operation treats all eight at once. A layout names its rows in order; a field of several
rows (a vector) names each row by a suffix:

    from envbake.layouts import PACKET
    PACKET.size                 # rows per record
    PACKET.row("n_y")           # the row of one component
    PACKET.rows("n")            # slice over the field's rows

kernels/layouts.h is this table as C macros (PACKET_N_Y, PACKET_RECORD, ...), which the kernels
include; it is generated, not edited: `python -m envbake.layouts` writes it again, and
tests/test_layouts.py checks that it matches byte for byte.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

LANES = 8  # lanes of a row: children per wide node, triangles per leaf packet (one float8)
XYZ = ("x", "y", "z")


@dataclass(frozen=True)
class Field:
    name: str
    parts: tuple[str, ...] = ()  # the suffixes of a vector's rows; () for one row
    doc: str = ""

    @property
    def width(self) -> int:
        return max(1, len(self.parts))


@dataclass(frozen=True)
class Layout:
    name: str   # the C macros' prefix, lower case
    size: int   # rows per record, unused ones included (for alignment)
    fields: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self):
        used = sum(f.width for f in self.fields)
        if used > self.size:
            raise ValueError(f"layout {self.name}: {used} rows do not fit a record of {self.size}")

    def offset(self, field: str) -> int:
        """The first row of `field`."""
        at = 0
        for f in self.fields:
            if f.name == field:
                return at
            at += f.width
        raise KeyError(f"layout {self.name} has no field {field!r}")

    def rows(self, field: str) -> slice:
        """The rows of `field`, as a slice."""
        at = self.offset(field)
        return slice(at, at + self._field(field).width)

    def row(self, name: str) -> int:
        """The row of a one-row field, or of one component of a vector ("n_y")."""
        for f in self.fields:
            if f.name == name and not f.parts:
                return self.offset(name)
            for i, part in enumerate(f.parts):
                if f"{f.name}_{part}" == name:
                    return self.offset(f.name) + i
        raise KeyError(f"layout {self.name} has no row {name!r}")

    @property
    def used(self) -> int:
        """Rows the fields take; the record's rows beyond them are padding."""
        return sum(f.width for f in self.fields)

    def _field(self, name: str) -> Field:
        return next(f for f in self.fields if f.name == name)


PACKET = Layout("packet", 32, (
    Field("a", XYZ, "corner a"),
    Field("ab", XYZ, "b - a"),
    Field("ac", XYZ, "c - a"),
    Field("bc", XYZ, "c - b"),
    Field("inv_ab2", (), "1 / |ab|^2"),
    Field("inv_ac2", (), "1 / |ac|^2"),
    Field("inv_bc2", (), "1 / |bc|^2"),
    Field("n", XYZ, "unit normal"),
    Field("m_ab", XYZ, "n x ab: in-plane normal of edge ab, pointing inside"),
    Field("m_bc", XYZ, "n x bc, likewise"),
    Field("m_ca", XYZ, "ac x n = n x ca, likewise"),
    Field("offset_bc", (), "ab . m_bc: the inside test's offset along m_bc (from a)"),
    Field("offset_ca", (), "ac . m_ca: likewise along m_ca"),
    Field("real", (), "1 for a triangle, 0 for a short packet's repeat of its last"),
), "a leaf packet: up to 8 triangles, lane k = triangle k; short packets repeat their last")

WIDE = Layout("wide", 20, (
    Field("lo", XYZ, "box min (+inf in an empty lane: never entered)"),
    Field("hi", XYZ, "box max (-inf in an empty lane)"),
    Field("centre", XYZ, "oriented box: centre"),
    Field("n", XYZ, "oriented box: unit axis across the lane's mean plane"),
    Field("reach_n", (), "oriented box: half extent along n; < 0: the lane has none"),
    Field("reach_u", (), "oriented box: half extent along u"),
    Field("ref", (), "the child, an int's bits: wide node index, ~packet, or 0 for an empty lane"),
    Field("reach_v", (), "oriented box: half extent along v = n x u"),
    Field("u", XYZ, "oriented box: unit in-plane axis"),
), "an 8-wide node: lane k describes child k")

MOMENT = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy")
EXPANSION = Layout("expansion", 16, (
    Field("centre", XYZ, "expansion centre: the area-weighted centroid"),
    Field("radius", (), "bounds every corner's distance from the centre"),
    Field("area", XYZ, "area vector: the sum of the triangles' area vectors a_t"),
    Field("trace", (), "trace of the first-order moment M_ij = sum_t a_t,i (c_t - centre)_j"),
    Field("m", MOMENT, "M's first 8 entries row-major; M_zz = trace - M_xx - M_yy"),
), "winding-number data of a wide node's children (Barill et al. 2018), lane k = child k")

LAYOUTS = (PACKET, WIDE, EXPANSION)
HEADER = "layouts.h"


def header() -> str:
    """kernels/layouts.h: every layout's rows and record size as C macros."""
    lines = [f"/* {HEADER} — generated by `python -m envbake.layouts` from envbake/layouts.py: do not edit.",
             " * The BVH's records as the kernels read them: float8 rows, lane k = child or triangle k;",
             " * each macro is a row's index in its record, *_RECORD the rows per record. */", "",
             "#ifndef ENVBAKE_LAYOUTS_H", "#define ENVBAKE_LAYOUTS_H", "",
             f"#define LANES {LANES}"]
    for layout in LAYOUTS:
        prefix = layout.name.upper()
        lines += ["", f"/* {layout.doc} */", f"#define {prefix}_RECORD {layout.size}"]
        for f in layout.fields:
            at = layout.offset(f.name)
            names = [f.name] if not f.parts else [f"{f.name}_{p}" for p in f.parts]
            for i, name in enumerate(names):
                comment = f"  /* {f.doc} */" if i == 0 and f.doc else ""
                lines.append(f"#define {prefix}_{name.upper()} {at + i}{comment}")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    """Write kernels/layouts.h beside the other kernel sources."""
    from .runtime import kernel_dir

    path = Path(argv[0]) if argv else kernel_dir() / HEADER
    path.write_text(header(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
