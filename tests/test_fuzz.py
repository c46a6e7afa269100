"""Fuzzing the formats envbake parses itself (issue 15, point 7): the KTX2, KTX1, DDS and OpenVDB
readers behind `envbake info`, the plain OBJ reader, the sidecars and manifest.json that `preview` reads,
a brick volume's sidecar and textures (`envbake info` of its atlas),
and the build manifest (TOML) with its state file (.envbake-build.json).

Each fuzzer mutates valid seed files with random.Random seeded by its name (so every run feeds the
same cases): bit flips, bytes and words set to boundary values (0, 0x7F, 0x80, 0xFF, 0x7FFFFFFF,
0xFFFFFFFF, 2^63, ...), cuts, chunks duplicated or deleted, and the header fields readers trust
(sizes, counts, offsets) set to hostile values; text formats also get their numbers, tokens and
lines swapped for hostile ones, and JSON / TOML their values for values of every other type.
A case passes when the reader raises EnvbakeError with one line that starts with the file's path,
or returns a result that is well formed against an independent check (the shapes the header
declares, trimesh for OBJ, strict JSON for what is written, ...). It fails on any other exception,
on a case that takes more than CASE_SECONDS, and on an allocation above ALLOC_FACTOR times the
bytes the case's files hold (plus a fixed slack).

Each fuzzer runs in a child process, which:
  - caps its address space (RLIMIT_AS) AS_HEADROOM above what it holds after its imports, so an
    allocation a header talks a reader into fails there, as a MemoryError (a failure) rather than
    taking the machine;
  - traces allocations (tracemalloc sees numpy's buffers and Python's objects), so the peak of a
    case measures what the reader asked for, touched or not: with overcommit, an untouched
    np.empty of gigabytes would not show in the resident size;
  - bounds each case with SIGALRM (Python code), and the parent's subprocess timeout ends a hang
    in C code.
Then a few rejected cases go through the real command line: exit 1 (or 2), one line on stderr
naming the file, no traceback. Run with -s to see the case counts and times; --fuzz-cases N (or
ENVBAKE_FUZZ_CASES=N) runs N cases per fuzzer. The defects they found are tested on files made by
hand in the tests of the modules they were in (test_ktx2, test_dds, test_cli, test_bvh, test_build,
test_preview).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import random
import re
import resource
import shutil
import signal
import struct
import subprocess
import sys
import time
import tomllib
import tracemalloc
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from .conftest import ROOT, no_constant, run_cli

CASE_SECONDS = 5.0          # one case; the readers take milliseconds (5 s leaves room for a loaded machine)
# A case may allocate ALLOC_FACTOR times the bytes of its files plus ALLOC_SLACK. Honest reading
# needs about 16x at most (r8 texels as float32, then float64 for info's statistics) and a 1 MiB
# inflate piece; a reader that believes a header claiming 65535^3 texels asks for gigabytes, far
# beyond either, so the bound is loose on purpose and no reader tuning can make it flaky.
ALLOC_FACTOR = 64
ALLOC_SLACK = 8 << 20       # 8 MiB (preview renders add their own buffers: PREVIEW_SLACK)
AS_HEADROOM = 1 << 30       # address space left to the child after its imports
CHILD_TIMEOUT = 300         # seconds for a whole fuzzer: its hang guard
CLI_CASES = 2               # rejected cases per fuzzer (from different seeds) run through the command line

# Boundary values: sizes and counts just past what a reader checks, signed/unsigned edges.
BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF)
WORDS = (0, 1, 2, 3, 4, 6, 7, 8, 16, 0x7F, 0x80, 0xFF, 0x100, 0xFFFF, 0x10000, 1 << 22, 0x7FFFFFFF,
         0x80000000, 0xFFFFFFFE, 0xFFFFFFFF, 1 << 32, (1 << 63) - 1, 1 << 63, (1 << 64) - 1)


class CaseTimeout(BaseException):
    """Raised by SIGALRM inside a case (a BaseException: readers' `except Exception` cannot hide it)."""


@dataclass
class Seed:
    """A valid file and what the mutators may aim at."""
    name: str
    data: bytes
    path: Path                                  # where each case's bytes are written
    fields: list = field(default_factory=list)  # (name, offset, struct format) of header fields
    kind: str = "binary"                        # binary, text, json or toml: which mutators apply
    extra: dict = field(default_factory=dict)   # what the fuzzer's check needs


# ------------------------------------------------------------------------------------------------
# Mutators


SIZE_FIELDS = ("pixelWidth", "pixelHeight", "pixelDepth", "width", "height", "depth")
SIZES = (0, 1, 3, 1 << 15, 0xFFFF, 1 << 16, 1 << 22, 0x7FFFFFFF, 0xFFFFFFFF)  # a 1 KB file claiming 65535^3 texels


def mutate_bytes(rng: random.Random, data: bytes, fields=()) -> tuple[bytes, list[str]]:
    """One to three byte-level mutations; with header fields, also one field set to a hostile value
    or all the size fields (width, height, depth) set to one huge one."""
    b, done = bytearray(data), []
    sizes = [f for f in fields if f[0] in SIZE_FIELDS]
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        ops = ["flip", "byte", "word", "cut", "duplicate", "delete"] + ["field"] * 4 * bool(fields) + ["size"] * bool(sizes)
        op = rng.choice(ops)
        if not b:  # cut to nothing: mutate the seed again
            b, op = bytearray(data), "restart"
        n = len(b)
        if op == "flip":
            p = rng.randrange(n)
            b[p] ^= 1 << rng.randrange(8)
            done.append(f"flip byte {p}")
        elif op == "byte":
            p, v = rng.randrange(n), rng.choice(BYTES)
            b[p] = v
            done.append(f"byte {p} = 0x{v:02x}")
        elif op == "word":
            size = rng.choice((2, 4, 8))
            p = rng.randrange(min(n, 256) if rng.random() < 0.7 else n) & ~(size - 1)
            v = rng.choice(WORDS) % (1 << (8 * size))
            b[p:p + size] = v.to_bytes(size, "little")[:n - p]
            done.append(f"u{8 * size} at {p} = {v}")
        elif op == "cut":
            p = rng.randrange(n)
            del b[p:]
            done.append(f"cut at {p}")
        elif op in ("duplicate", "delete"):
            start = rng.randrange(n)
            end = min(n, start + rng.choice((1, 4, 16, 64, 256)))
            if op == "duplicate":
                p = rng.randrange(n + 1)
                b[p:p] = b[start:end]
                done.append(f"copy {start}..{end} to {p}")
            else:
                del b[start:end]
                done.append(f"delete {start}..{end}")
        elif op == "field":
            name, offset, fmt = rng.choice(fields)
            size = struct.calcsize(fmt)
            if offset + size > n:
                continue
            (old,) = struct.unpack_from(fmt, b, offset)
            v = rng.choice([*WORDS, old + 1, old - 1, old * 2, old + 4, n, n - offset, n + 1]) % (1 << (8 * size))
            struct.pack_into(fmt, b, offset, v)
            done.append(f"{name} = {v}")
        elif op == "size":
            v = rng.choice(SIZES)
            for name, offset, fmt in sizes:
                if offset + struct.calcsize(fmt) <= n:
                    struct.pack_into(fmt, b, offset, v)
            done.append(f"{', '.join(f[0] for f in sizes)} = {v}")
        else:
            done.append("restart")
    return bytes(b), done


NUMBERS = ("0", "-0", "1", "-1", "3", "2147483647", "4294967295", "9223372036854775807", "-9223372036854775808",
           "99999999999999999999999", "1e308", "-1e308", "1e999", "1e-320", "nan", "NaN", "inf", "-inf",
           "0x10", "1.5", "", "#", "/", "//", "1/2/3", "1//", "\x00", "\xff")
TOKEN = b"[-+0-9.eEa-zA-Z/#]+"


def mutate_text(rng: random.Random, data: bytes) -> tuple[bytes, list[str]]:
    """One to three token- or line-level mutations (hostile numbers, lost tokens and lines, junk),
    or byte-level ones."""
    text, done = data, []
    for _ in range(rng.choice((1, 1, 2, 3))):
        op = rng.choice(("number", "number", "drop-token", "drop-line", "copy-line", "swap-lines", "junk", "bytes"))
        lines = text.split(b"\n")
        tokens = list(re.finditer(TOKEN, text))
        if op == "number" and tokens:
            t, v = rng.choice(tokens), rng.choice(NUMBERS)
            text = text[:t.start()] + v.encode("latin-1") + text[t.end():]
            done.append(f"token {t.group()!r} -> {v!r}")
        elif op == "drop-token" and tokens:
            t = rng.choice(tokens)
            text = text[:t.start()] + text[t.end():]
            done.append(f"drop token {t.group()!r}")
        elif op == "drop-line" and len(lines) > 1:
            i = rng.randrange(len(lines))
            text = b"\n".join(lines[:i] + lines[i + 1:])
            done.append(f"drop line {i + 1}")
        elif op == "copy-line":
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines) + 1)
            text = b"\n".join(lines[:j] + [lines[i]] + lines[j:])
            done.append(f"copy line {i + 1} to {j + 1}")
        elif op == "swap-lines" and len(lines) > 1:
            i, j = rng.sample(range(len(lines)), 2)
            lines[i], lines[j] = lines[j], lines[i]
            text = b"\n".join(lines)
            done.append(f"swap lines {i + 1}, {j + 1}")
        elif op == "junk":
            p = rng.randrange(len(text) + 1)
            junk = bytes(rng.randrange(256) for _ in range(rng.choice((1, 3, 16))))
            text = text[:p] + junk + text[p:]
            done.append(f"junk {junk!r} at {p}")
        else:
            text, more = mutate_bytes(rng, text)
            done += more
    return text, done


def hostile_values(rng: random.Random):
    """A value of any JSON/TOML type, chosen to break a reader that trusts types and ranges."""
    return rng.choice((None, True, False, 0, -1, 1, 3, 2 ** 31, 2 ** 63 - 1, -2 ** 63, 10 ** 30, 0.5, -0.5,
                       1e308, -1e308, math.nan, math.inf, -math.inf, "", "x", ".", "..", "../x", "/dev/zero",
                       "{stem", "{0}", "{name!r}", "{stem.upper}", "a" * 300, "\u00e9\u0000", [], [1, 2], [1, 2, 3],
                       ["a", "b"], [[1]], {}, {"a": 1}, {"file": "x"}))


def _paths(node, prefix=()):
    """Every (path, value) inside a JSON-like tree."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def mutate_tree(rng: random.Random, tree) -> tuple[object, list[str]]:
    """One to three structural mutations: a value swapped for a hostile one, a key or item dropped
    or copied, a key added; the tree (a deep copy) and what was done."""
    tree, done = json.loads(json.dumps(tree)), []
    for _ in range(rng.choice((1, 1, 2, 3))):
        path, node = rng.choice(list(_paths(tree)))
        if not path:
            continue
        parent = tree
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        op = rng.choice(("replace", "replace", "replace", "drop", "copy", "add"))
        if op == "replace":
            parent[key] = value = hostile_values(rng)
            done.append(f"{'.'.join(map(str, path))} = {value!r:.40}")
        elif op == "drop":
            del parent[key]
            done.append(f"drop {'.'.join(map(str, path))}")
        elif op == "copy" and isinstance(parent, list):
            parent.insert(rng.randrange(len(parent) + 1), json.loads(json.dumps(node)))
            done.append(f"copy {'.'.join(map(str, path))}")
        elif isinstance(parent, dict):  # add (or copy, in a table: add)
            name = rng.choice(("x", "file", "kind", "dims", "path", "levels", "version", "outputs", "inputs"))
            parent[name] = value = hostile_values(rng)
            done.append(f"{'.'.join(map(str, path[:-1] + (name,)))} = {value!r:.40}")
    return tree, done


def mutate_json(rng, seed: Seed):
    if rng.random() < 0.7:
        tree, done = mutate_tree(rng, json.loads(seed.data))
        return json.dumps(tree, indent=2).encode(), done   # NaN and Infinity as Python writes them
    return mutate_text(rng, seed.data)


def mutate_toml(rng, seed: Seed):
    if rng.random() < 0.6:
        tree, done = mutate_tree(rng, tomllib.loads(seed.data.decode()))
        return toml_text(tree).encode(), done
    return mutate_text(rng, seed.data)


def toml_text(data: dict) -> str:
    """A TOML document for a manifest-like tree: top-level keys, then [[bake]] tables."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(map(value, v)) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + "}"
        return json.dumps(str(v))

    bakes = data.get("bake")
    tables = bakes if isinstance(bakes, list) and all(isinstance(t, dict) for t in bakes) else None
    lines = [f"{json.dumps(k)} = {value(v)}" for k, v in data.items() if not (k == "bake" and tables is not None)]
    for table in tables or []:
        lines += ["", "[[bake]]"] + [f"{json.dumps(k)} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def mutate(rng, seed: Seed):
    if seed.kind == "json":
        return mutate_json(rng, seed)
    if seed.kind == "toml":
        return mutate_toml(rng, seed)
    if seed.kind == "text":
        return mutate_text(rng, seed.data)
    return mutate_bytes(rng, seed.data, seed.fields)


# ------------------------------------------------------------------------------------------------
# Seeds and checks, per fuzzer. A check gets the seed (its path holds the case) and returns when
# the result is well formed; it raises AssertionError when not. EnvbakeError passes through.


def _ktx2_fields(data: bytes) -> list:
    level_count = max(1, struct.unpack_from("<I", data, 40)[0])
    dfd_off, _, kvd_off, _ = struct.unpack_from("<4I", data, 48)
    names = ("vkFormat", "typeSize", "pixelWidth", "pixelHeight", "pixelDepth", "layerCount", "faceCount",
             "levelCount", "supercompressionScheme", "dfdByteOffset", "dfdByteLength", "kvdByteOffset",
             "kvdByteLength")
    fields = [(name, 12 + 4 * i, "<I") for i, name in enumerate(names)]
    fields += [("sgdByteOffset", 64, "<Q"), ("sgdByteLength", 72, "<Q")]
    for i in range(level_count):
        fields += [(f"level {i} byteOffset", 80 + 24 * i, "<Q"), (f"level {i} byteLength", 88 + 24 * i, "<Q"),
                   (f"level {i} uncompressedByteLength", 96 + 24 * i, "<Q")]
    fields += [("dfdTotalSize", dfd_off, "<I"), ("DFD vendor/type", dfd_off + 4, "<I"),
               ("DFD descriptorBlockSize", dfd_off + 10, "<H"), ("DFD colorModel", dfd_off + 12, "<B"),
               ("DFD texelBlockDimension0", dfd_off + 16, "<B"), ("DFD texelBlockDimension2", dfd_off + 18, "<B"),
               ("DFD bytesPlane0", dfd_off + 20, "<B"), ("DFD sample 0 bitLength", dfd_off + 30, "<B"),
               ("DFD sample 0 channel", dfd_off + 31, "<B"), ("KVD entry 0 length", kvd_off, "<I")]
    return fields


def _block_texture(fmt: str, shape: str, seed: int):
    """test_ktx2's random texture of `fmt`; a block format gets random RGB levels, which its kernels
    encode here, before the fuzzer's limits (its cases decode the blocks, in numpy)."""
    from envbake.formats import FORMATS
    from envbake.texture import Texture

    from .test_ktx2 import make_texture

    if not FORMATS[fmt].compressed:
        return make_texture(fmt, shape, seed=seed)
    rgb = make_texture("rgb9e5", shape, seed=seed)
    return Texture(rgb.kind, [np.exp(4 * lv) for lv in rgb.levels], fmt)   # 1 .. 9e6, clamped to 65504


def _ktx2_seeds(tmp: Path) -> list[Seed]:
    from envbake import ktx2

    from .test_ktx2 import make_texture

    seeds = []
    for fmt, shape, zstd in (("rgba16f", "cube", None), ("rgb9e5", "2d-partial-odd", None), ("r8", "3d", None),
                             ("rgba32f", "2d", 3), ("r16f", "cube", 9), ("b10g11r11", "3d", 1),
                             ("bc6h", "cube", None), ("bc6h", "2d-partial-odd", 3), ("astc-hdr-4x4", "cube", None),
                             ("astc-hdr-6x6", "2d-partial-odd", None)):
        data = ktx2.encode(_block_texture(fmt, shape, len(seeds)), zstd_level=zstd)
        seeds.append(Seed(f"{fmt} {shape}{' zstd' if zstd else ''}", data, tmp / "case.ktx2", _ktx2_fields(data)))
    # A vkFormat envbake does not decode (R8G8B8A8_UNORM over an 8-byte DFD): the layout-only path.
    data = bytearray(ktx2.encode(make_texture("rgba16f", "2d", seed=9)))
    struct.pack_into("<2I", data, 12, 37, 1)
    seeds.append(Seed("VkFormat 37", bytes(data), tmp / "case.ktx2", _ktx2_fields(bytes(data))))
    return seeds


def _ktx1_seeds(tmp: Path) -> list[Seed]:
    from .test_ktx2 import (GL_FLOAT, GL_HALF_FLOAT, GL_RED, GL_RGB, GL_RGB9_E5, GL_RGB16F, GL_RGBA, GL_RGBA32F,
                            GL_R16F, GL_UNSIGNED_INT_5_9_9_9_REV, ktx1_file)

    rng = np.random.default_rng(5)

    def chain(w, h, c, dtype, n):
        return [[rng.uniform(0, 4, (max(1, h >> i), max(1, w >> i), c)).astype(dtype).tobytes()] for i in range(n)]

    cube = [[rng.uniform(0, 1, (max(1, 4 >> i), max(1, 4 >> i), 1)).astype(">f2").tobytes() for _ in range(6)]
            for i in range(3)]
    words = rng.integers(0, 1 << 32, (4, 4), dtype=np.uint64).astype("<u4")
    files = {"rgba32f 8x4": ktx1_file(GL_FLOAT, 4, GL_RGBA, GL_RGBA32F, 8, 4, 1, chain(8, 4, 4, "<f4", 4)),
             "rgb16f 5x3": ktx1_file(GL_HALF_FLOAT, 2, GL_RGB, GL_RGB16F, 5, 3, 1, chain(5, 3, 3, "<f2", 3)),
             "r16f cube big-endian": ktx1_file(GL_HALF_FLOAT, 2, GL_RED, GL_R16F, 4, 4, 6, cube, endian=">"),
             "rgb9e5 4x4": ktx1_file(GL_UNSIGNED_INT_5_9_9_9_REV, 4, GL_RGB, GL_RGB9_E5, 4, 4, 1, [[words.tobytes()]]),
             "GL_RGBA8 (not decoded)": ktx1_file(0x1401, 1, GL_RGBA, 0x8058, 4, 4, 1, [[bytes(64)]])}
    from envbake import ktx1

    for fmt in ("bc6h", "astc-hdr-6x6"):   # block-compressed cubes as the filament preset writes them
        ktx1.write(tmp / "seed.ktx", _block_texture(fmt, "cube", len(files)))
        files[f"{fmt} cube"] = (tmp / "seed.ktx").read_bytes()
    names = ("endianness", "glType", "glTypeSize", "glFormat", "glInternalFormat", "glBaseInternalFormat",
             "pixelWidth", "pixelHeight", "pixelDepth", "numberOfArrayElements", "numberOfFaces",
             "numberOfMipmapLevels", "bytesOfKeyValueData")
    seeds = []
    for name, data in files.items():
        e = "<" if name.find("big") < 0 else ">"
        (kv,) = struct.unpack_from(e + "I", data, 60)
        fields = [(f, 12 + 4 * i, e + "I") for i, f in enumerate(names)]
        fields += [("level 0 imageSize", 64 + kv, e + "I"), ("KVD entry 0 length", 64, e + "I")]
        seeds.append(Seed(name, data, tmp / "case.ktx", fields))
    return seeds


def _dds_seeds(tmp: Path) -> list[Seed]:
    from envbake import dds

    from .test_ktx2 import make_texture

    names = [("size", 4), ("flags", 8), ("height", 12), ("width", 16), ("pitch", 20), ("depth", 24),
             ("mipMapCount", 28), ("pf.size", 76), ("pf.flags", 80), ("pf.fourCC", 84), ("caps", 108),
             ("caps2", 112), ("dxgiFormat", 128), ("resourceDimension", 132), ("miscFlag", 136),
             ("arraySize", 140), ("miscFlags2", 144)]
    fields = [(name, offset, "<I") for name, offset in names]
    seeds = []
    for fmt, shape in (("rgba16f", "cube"), ("b10g11r11", "2d"), ("r32f", "3d"), ("r8", "2d-partial-odd"),
                       ("rg16f", "3d"), ("bc6h", "cube"), ("bc6h", "2d-partial-odd")):
        data = dds.encode(_block_texture(fmt, shape, len(seeds)))
        seeds.append(Seed(f"{fmt} {shape}", data, tmp / "case.dds", fields))
    return seeds


def _texture_check(seed: Seed):
    """`envbake info` in-process: the report is strict JSON, its text renders, and every level has
    the shape the header's type and size give it, with the format's channel count."""
    from envbake import info
    from envbake.formats import FORMATS

    report = info.describe_file(seed.path)
    json.dumps(report, allow_nan=False)
    info.format_text(report)
    kind, w, h, d = report["type"], report["width"], report["height"], report["depth"]
    assert kind in ("2d", "cube", "3d") and w >= 1 and h >= 1
    for i, stats in enumerate(report["level_stats"]):
        ww, hh = max(1, w >> i), max(1, h >> i)
        want = {"2d": [hh, ww], "cube": [6, hh, ww], "3d": [max(1, d >> i), hh, ww]}[kind]
        assert stats["shape"] == want, (i, stats["shape"], want)
        if report["format"] in FORMATS:
            assert len(stats["min"]) == FORMATS[report["format"]].channels
    if report["format"] in FORMATS and report["container"] != "ktx1":
        assert report["level_count"] >= 1


def _obj_seeds(tmp: Path) -> list[Seed]:
    cube = ("# a cube of quads, with the records a plain reader skips\nmtllib cube.mtl\no cube\n"
            "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
            "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\ng side\nusemtl m\ns 1\n"
            "f 1/1/1 4/2/1 3/3/1 2/1/1\nf 5/1 6/2 7/3 8/1\nf 1//1 2//1 6//1 5//1\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n")
    prism = ("v 0 0 0\r\nv 1 0 0\r\nv 1.5 1 0\r\nv 0.5 1.6 0\r\nv -0.5 1 0\r\nv 0.5 0.6 1.25e0\r\n"
             "f 1 5 4 3 2\r\nf 1 2 6\r\nf 2 3 6\r\nf 3 4 6\r\nf 4 5 6\r\nf 5 1 6 # a comment\r\n")
    rng = np.random.default_rng(3)   # a bumpy octahedron: more numbers to corrupt
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]) * rng.uniform(0.5, 2, (6, 1))
    f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    octa = "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    relative = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 -1\n"
    return [Seed(name, text.encode(), tmp / "case.obj", kind="text")
            for name, text in (("cube", cube), ("prism crlf", prism), ("octahedron", octa),
                               ("relative indices (trimesh)", relative))]


def _triangles(vertices, faces) -> np.ndarray:
    """The triangles as sorted rows of 9 coordinates: the same for any vertex order or duplication."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)].reshape(-1, 9)
    return tri[np.lexsort(tri.T[::-1])]


def _obj_check(seed: Seed):
    """load_mesh: int64 (F, 3) faces inside (V, 3) float64 vertices, finite where used; where the plain
    reader took the file, the same triangles as trimesh reads (when trimesh reads it)."""
    import trimesh

    from envbake import mesh as m

    result = m.load_mesh(seed.path)
    v, f = result.vertices, result.faces
    assert v.dtype == np.float64 and v.ndim == 2 and v.shape[1] == 3
    assert f.dtype == np.int64 and f.ndim == 2 and f.shape[1] == 3 and len(f) == result.report["triangles"]
    assert f.min() >= 0 and f.max() < len(v) and np.isfinite(v[f]).all()
    plain = m._read_plain_obj(seed.path)
    if plain is None:
        return
    try:
        ref = trimesh.load(str(seed.path), process=False, force="mesh")
    except Exception:
        return  # trimesh cannot read it (e.g. a comment after a face): nothing to compare with
    if np.asarray(ref.vertices).ndim == 2 and np.asarray(ref.vertices).shape[1] == 3:
        np.testing.assert_array_equal(_triangles(*plain), _triangles(ref.vertices, ref.faces))


# -- the build manifest and its state file ---------------------------------------------------------

MANIFESTS = {
    "all kinds": """# every kind, with options of every TOML type
[[bake]]
kind = "cubemap"
inputs = ["hdri/*.exr"]
output = "baked/{stem}_cube.ktx2"
face_size = 64
format = "rgb9e5"
rotate = 90.0
mips = true

[[bake]]
kind = "prefilter"
inputs = "hdri/sky.exr"
output = "baked/{stem}_ibl"
face_size = 32
levels = 4
ndf = "beckmann"
skybox = true
zstd = 5

[[bake]]
kind = "lut"
output = "baked/lut.ktx2"
size = 64
multiscatter = false

[[bake]]
kind = "sdf"
inputs = ["meshes/a*.obj", "meshes/extra.obj"]
output = "baked/{name}.sdf.ktx2"
voxel-size = 0.05
padding = 3
sign = "parity"
beta = 2.5
""",
    "one bake": """[[bake]]
kind = 'sdf'  # literal strings and comments
inputs = ['meshes/a.obj']
output = "baked/a_sdf.dds"
resolution = 32
format = "r8"
""",
}


def _manifest_seeds(tmp: Path) -> list[Seed]:
    for rel in ("hdri/sky.exr", "hdri/sea.exr", "meshes/a.obj", "meshes/extra.obj"):
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_bytes(b"placeholder: plan() reads no input")
    return [Seed(name, text.encode(), tmp / "envbake.toml", kind="toml") for name, text in MANIFESTS.items()]


def _manifest_check(seed: Seed):
    """plan(): ManifestError naming the manifest, or jobs whose options are the kind's dataclass,
    pass its check and hold no NaN or infinity; with keep_going, each bad bake a failed job."""
    from envbake import build as eb
    from envbake import options as stage_options

    for keep_going in (False, True):
        for job in eb.plan(seed.path, keep_going=keep_going):
            if job.status == "failed":
                assert keep_going or "matches no file" in job.error, job.error
                assert job.error.startswith(str(seed.path)) and "\n" not in job.error, job.error
                continue
            stage = eb.KINDS[job.kind]
            assert type(job.options) is getattr(stage_options, stage.options.__name__)
            stage.check(job.options)
            for name, value in dataclasses.asdict(job.options).items():
                assert not isinstance(value, float) or math.isfinite(value), (name, value)
            assert isinstance(job.output, str) and job.output
            assert all(isinstance(p, str) for p in job.inputs)


def _state_jobs(tmp: Path):
    """Three finished jobs, their outputs on disk, and the state file a build would have written."""
    from envbake import build as eb

    outputs = {"baked/sky_cube.ktx2": ["baked/sky_cube.ktx2", "baked/sky_cube.ktx2.json"],
               "baked/sky_ibl": ["baked/sky_ibl/manifest.json", "baked/sky_ibl/specular.ktx2"],
               "baked/a_sdf.ktx2": ["baked/a_sdf.ktx2", "baked/a_sdf.ktx2.json"]}
    jobs, entries = [], {}
    for i, (output, files) in enumerate(outputs.items()):
        for rel in files:
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(f"output {rel}".encode())
        (tmp / "hdri").mkdir(exist_ok=True)
        (tmp / "hdri" / "sky.exr").write_bytes(b"an input: no state may name it")
        job = eb.Job("cubemap", ["hdri/sky.exr"], output, 1 + i, key=hashlib.sha256(output.encode()).hexdigest())
        jobs.append(job)
        entries[output] = {"key": job.key, "outputs": {rel: hashlib.sha256((tmp / rel).read_bytes()).hexdigest()
                                                       for rel in files}}
    state = {"version": eb.STATE_VERSION, "envbake_version": "0.1.0", "outputs": entries}
    return jobs, json.dumps(state, indent=2).encode()


def _state_seeds(tmp: Path) -> list[Seed]:
    from envbake import build as eb

    jobs, data = _state_jobs(tmp)
    return [Seed("state", data, tmp / eb.STATE_FILE, kind="json", extra={"jobs": jobs})]


def _owned(rel: str, output: str) -> bool:
    """Whether `rel` is one of the files a job writing `output` can have written: the output, its
    sidecar, or a file inside it (a prefilter folder)."""
    return ".." not in Path(rel).parts and (rel in (output, output + ".json") or rel.startswith(output + "/"))


def _state_check(seed: Seed):
    """The state loads whatever the file holds; a job is intact only when every output it lists has
    its recorded sha256; no job's outputs name a file it could not have written (a build deletes the
    ones a re-bake no longer writes); and saving over it gives a state that loads."""
    from envbake import build as eb

    root = seed.path.parent
    state = eb.state.State(seed.path)
    intact = 0
    for job in seed.extra["jobs"]:
        outputs = state.outputs(job.output)
        assert isinstance(outputs, dict)
        assert all(isinstance(rel, str) and _owned(rel, job.output) for rel in outputs), outputs
        if state.intact(root, job):
            intact += 1
            assert outputs and all(hashlib.sha256((root / rel).read_bytes()).hexdigest() == digest
                                   for rel, digest in outputs.items())
    seed.extra["checked"] = seed.extra.get("checked", 0) + 1
    if seed.extra["checked"] % 4 == 0:  # a save syncs the disk (10 ms): every fourth case
        job = seed.extra["jobs"][0]
        state.set(job.output, job.key, {job.output: "0" * 64})
        state.save()
        assert eb.state.State(seed.path).outputs(job.output) == {job.output: "0" * 64}
    return f"{intact} of 3 intact"


# -- preview's sidecars and manifest.json ----------------------------------------------------------

PREVIEW_SLACK = 96 << 20   # a preview's own buffers (pictures, HDRI tables, kernels' outputs)


def _preview_seeds(tmp: Path) -> list[Seed]:
    """Real outputs of tiny bakes: an IBL folder, a LUT, an SDF volume as KTX2, as raw and as bricks."""
    from .test_preview import tiny_bakes

    tiny_bakes(tmp)
    seeds = []
    for name, target, sidecar in (("IBL manifest.json", "sky_ibl", "sky_ibl/manifest.json"),
                                  ("LUT sidecar (--lut of the IBL)", "sky_ibl", "lut.ktx2.json"),
                                  ("LUT sidecar", "lut.ktx2", "lut.ktx2.json"),
                                  ("SDF sidecar", "tet.ktx2", "tet.ktx2.json"),
                                  ("raw SDF sidecar", "tet.raw", "tet.raw.json"),
                                  ("brick volume sidecar", "tetb.ktx2", "tetb.ktx2.json")):
        seeds.append(Seed(name, (tmp / sidecar).read_bytes(), tmp / sidecar, kind="json",
                          extra={"target": tmp / target, "root": tmp}))
    return seeds


def _preview_check(seed: Seed):
    """preview() of the folder or file whose JSON the case replaced: a picture of the asked size and
    figures that are strict JSON (no NaN or infinity written)."""
    import envbake.preview as pv

    from .test_preview import PREVIEW

    out = seed.extra["root"] / "preview.png"
    options = pv.PreviewOptions(**PREVIEW, lut=str(seed.extra["root"] / "lut.ktx2"))
    result = pv.preview(seed.extra["target"], out, options)
    assert result.image.shape == (PREVIEW["height"], PREVIEW["width"], 3) and result.image.dtype == np.uint8
    json.loads(out.with_suffix(".json").read_text(), parse_constant=no_constant)


def _vdb_band(half_width: float = 3.0):
    """A small band (a sphere, distances from numpy) with leaves, inside leaf tiles and both signs."""
    from envbake import band
    from envbake.sdf import Grid

    n = 32
    grid = Grid((n, n, n), (-1.0, -1.0, -1.0), 2.0 / n, (-1.0,) * 3, (1.0,) * 3)
    i = (np.arange(n) + 0.5) * grid.voxel_size - 1.0
    z, y, x = np.meshgrid(i, i, i, indexing="ij")
    volume = (np.sqrt(x * x + y * y + z * z) - 0.7).astype(np.float32)
    return band.from_dense(volume, grid, half_width, 8)


def _vdb_fields(data: bytes) -> list:
    """The header's and the first grid's counts, sizes and offsets (the layout of envbake.vdb), as
    unsigned fields (the mutator's values wrap)."""
    fields = [("file version", 8, "<I"), ("library major", 12, "<I"), ("has grid offsets", 20, "<B"),
              ("file metadata count", 57, "<I"), ("grid count", 61, "<I"), ("grid name length", 65, "<I")]
    pos = 65
    for what in ("grid name", "grid type", "instance parent"):
        (n,) = struct.unpack_from("<I", data, pos)
        fields.append((f"{what} length", pos, "<I"))
        pos += 4 + n
    fields += [("grid offset", pos, "<Q"), ("block offset", pos + 8, "<Q"), ("end offset", pos + 16, "<Q")]
    (grid_pos,) = struct.unpack_from("<q", data, pos)
    fields += [("compression flags", grid_pos, "<I"), ("grid metadata count", grid_pos + 4, "<I"),
               ("first metadata name length", grid_pos + 8, "<I")]
    at = data.find(b"UniformScaleTranslateMap")
    if at > 0:
        root = at + 24 + 18 * 8
        fields += [("map type length", at - 4, "<I"), ("buffer count", root, "<I"),
                   ("root tiles", root + 8, "<I"), ("root children", root + 12, "<I"),
                   ("upper node origin x", root + 16, "<I"), ("upper node metadata byte", root + 28 + 8192, "<B")]
    (block_pos,) = struct.unpack_from("<q", data, pos + 8)
    fields += [("first leaf metadata byte", block_pos + 64, "<B"), ("first leaf value size", block_pos + 65, "<Q"),
               ("first Blosc header", block_pos + 73, "<I"), ("first Blosc bytes", block_pos + 77, "<I"),
               ("first Blosc block size", block_pos + 81, "<I"), ("first Blosc stream size", block_pos + 93, "<I")]
    return fields


def _vdb_seeds(tmp: Path) -> list[Seed]:
    from envbake import vdb

    seeds = []
    for name, kwargs in (("blosc", {}), ("zip", {"codec": "zip"}), ("half", {"half": True}),
                         ("blosc band 1.5", {"half_width": 1.5})):
        half_width = kwargs.pop("half_width", 3.0)
        data = b"".join(vdb.encode(_vdb_band(half_width), "sphere", **kwargs))
        seeds.append(Seed(name, data, tmp / "case.vdb", _vdb_fields(data)))
    return seeds


def _vdb_check(seed: Seed):
    """`envbake info` of a .vdb: strict JSON, text that renders, and counts that agree with one
    another (no more active voxels than the leaves and active tiles hold, bounds that contain them)."""
    from envbake import info

    report = info.describe_file(seed.path)
    json.dumps(report, allow_nan=False)
    info.format_text(report)
    assert report["container"] == "vdb"
    for grid in report["grids"]:
        if "active_voxels" not in grid:
            continue
        assert 0 <= grid["active_voxels"] <= 512 * grid["leaf_nodes"] + grid["active_tiles"] * 4096 ** 3
        if grid["index_bbox"] is not None:
            lo, hi = np.array(grid["index_bbox"], np.int64)
            assert np.all(lo <= hi) and grid["active_voxels"] <= np.prod(hi - lo + 1)
        else:
            assert grid["active_voxels"] == 0
        if grid["value_range"] is not None:
            assert grid["value_range"][0] <= grid["value_range"][1]


# -- brick volumes (envbake sdf --sparse): the sidecar and the textures it names, behind `envbake info` --

def _bricks_seeds(tmp: Path) -> list[Seed]:
    """A tiny brick volume (a tetrahedron, N = 16, 2 mips): its sidecar, atlas and indirections."""
    import envbake

    folder = tmp / "bricks"
    folder.mkdir()
    (tmp / "tet.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    envbake.sdf(str(tmp / "tet.obj"), str(folder / "tet.ktx2"), envbake.SdfOptions(resolution=16, padding=1,
                                                                                   sparse=True, mips=2, format="r8"))
    extra = {"target": folder / "tet.ktx2", "root": folder}
    seeds = [Seed("brick sidecar", (folder / "tet.ktx2.json").read_bytes(), folder / "tet.ktx2.json", kind="json",
                  extra=extra)]
    for name in ("tet.ktx2", "tet.mip0.ktx2", "tet.mip1.ktx2"):
        data = (folder / name).read_bytes()
        seeds.append(Seed(f"brick {name}", data, folder / name, _ktx2_fields(data), extra=extra))
    return seeds


def _bricks_check(seed: Seed):
    """`envbake info` of the atlas: strict JSON, and a brick volume whose counts add up and whose
    lookups (envbake.bricks.sample) are finite."""
    from envbake import bricks, info

    report = info.describe_file(seed.extra["target"])
    json.dumps(report, allow_nan=False)
    info.format_text(report)
    b = report.get("brick_volume")
    if b is None:  # the sidecar no longer says it is one: a plain texture's report
        return None
    assert b["bricks"] == sum(m["bricks"] for m in b["mips"]) <= np.prod(b["atlas_bricks"])
    volume = bricks.read(seed.extra["target"])
    lo = np.asarray(volume.origin)
    points = lo + np.random.default_rng(0).uniform(-1, 3, (64, 3))
    assert np.isfinite(bricks.sample(volume, points)).all()


# name -> (seed maker, check, cases). Each count reaches, with room to spare, the first case that
# hits each defect the fuzzers found in the code before its fix (docs/testing.md lists them); a long
# run takes --fuzz-cases N.
FUZZERS = {
    "ktx2": (_ktx2_seeds, _texture_check, 400),
    "ktx1": (_ktx1_seeds, _texture_check, 400),
    "dds": (_dds_seeds, _texture_check, 400),
    "obj": (_obj_seeds, _obj_check, 300),
    "manifest": (_manifest_seeds, _manifest_check, 400),
    "state": (_state_seeds, _state_check, 600),
    "preview": (_preview_seeds, _preview_check, 200),
    "vdb": (_vdb_seeds, _vdb_check, 400),
    "bricks": (_bricks_seeds, _bricks_check, 300),
}


def _names_file(message: str, seed: Seed) -> bool:
    """The message is one line and starts with the case's file (preview: any file of its bake, as
    the case may point the record at another one)."""
    root = seed.extra.get("root")
    return "\n" not in message and message.startswith(str(root) if root else str(seed.path))


# ------------------------------------------------------------------------------------------------
# The child process


def child_main(name: str, folder: str, cases: str = "") -> None:
    """Run fuzzer `name` (`cases` cases, or its own count) on seeds made in `folder`; print one JSON
    line of results."""
    from envbake.errors import EnvbakeError

    make_seeds, check, default_cases = FUZZERS[name]
    cases = int(cases) if cases else default_cases
    tmp = Path(folder)
    seeds = make_seeds(tmp)
    failures, kept = [], []
    for seed in seeds:   # the seeds read (and every lazy import happens before the limits)
        seed.path.write_bytes(seed.data)
        try:
            check(seed)
        except (EnvbakeError, AssertionError) as exc:
            failures.append({"case": -1, "seed": seed.name, "mutations": [], "error": f"seed: {exc!r}"})
    if name == "obj":
        import trimesh  # noqa: F401  (the fallback reader: imported here, not inside a timed case)

    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _address_space() + AS_HEADROOM
    if hard == resource.RLIM_INFINITY or limit < hard:
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    signal.signal(signal.SIGALRM, _on_alarm)
    rng = random.Random(f"envbake-fuzz-{name}")
    outcomes: dict[str, int] = {}
    slowest, worst_ratio = 0.0, 0.0
    slack = PREVIEW_SLACK if name == "preview" else ALLOC_SLACK
    tracemalloc.start()
    t0 = time.perf_counter()
    for case in range(cases):
        seed = seeds[case % len(seeds)]
        data, mutations = mutate(rng, seed)
        seed.path.write_bytes(data)
        budget = ALLOC_FACTOR * _case_bytes(seed, data) + slack
        tracemalloc.reset_peak()
        start_memory = tracemalloc.get_traced_memory()[0]
        start = time.perf_counter()
        error, outcome = None, None
        signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
        try:
            outcome = check(seed) or "read"
        except EnvbakeError as exc:
            outcome = "rejected"
            if not _names_file(str(exc), seed):
                error = f"message does not name the file in one line: {exc}"
            elif len(kept) < CLI_CASES and all(k["seed"] != seed.name for k in kept):
                kept.append(_keep(tmp, name, seed, case, str(exc)))
        except CaseTimeout:
            error = f"took more than {CASE_SECONDS} s"
        except Exception as exc:  # a MemoryError here is the address-space cap at work
            error = "".join(traceback.format_exception_only(exc)).strip() + " at " + _where(exc)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        seconds = time.perf_counter() - start
        if outcome:
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        slowest = max(slowest, seconds)
        peak = tracemalloc.get_traced_memory()[1] - start_memory
        worst_ratio = max(worst_ratio, peak / budget)
        if error is None and peak > budget:
            error = f"allocated {peak} bytes for a {len(data)}-byte file (budget {budget})"
        if error:
            failures.append({"case": case, "seed": seed.name, "mutations": mutations, "error": error[:600]})
            (tmp / f"failure-{case}{seed.path.suffix}").write_bytes(data)
        seed.path.write_bytes(seed.data)  # the next case mutates another seed: this one reads as it was
    tracemalloc.stop()
    print(json.dumps({"fuzzer": name, "cases": cases, "outcomes": outcomes,
                      "seconds": round(time.perf_counter() - t0, 2), "slowest_case": round(slowest, 3),
                      "peak_of_budget": round(worst_ratio, 3), "failures": failures[:30],
                      "failure_count": len(failures), "cli": kept}))


def _on_alarm(signum, frame):
    raise CaseTimeout


def _address_space() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def _case_bytes(seed: Seed, data: bytes) -> int:
    """Bytes of the files a case reads: the mutated one, and for preview the rest of its bake."""
    root = seed.extra.get("root")
    if root is None:
        return len(data)
    return sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file() and p.suffix != ".png")


def _where(exc: BaseException) -> str:
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    return f"{Path(frame.filename).name}:{frame.lineno} ({frame.name})"


def _keep(tmp: Path, name: str, seed: Seed, case: int, message: str) -> dict:
    """A rejected case, copied where the command line can read it: (argv, the path it must name)."""
    where = tmp / "cli" / f"{case}"
    if name == "bricks":    # the whole volume, with the case's file in it
        shutil.copytree(seed.extra["root"], where, ignore=shutil.ignore_patterns("cli", "failure-*"))
        argv = ["info", where / seed.extra["target"].name]
        named = str(where)
    elif name == "preview":   # the whole bake, with the case's JSON in it
        shutil.copytree(seed.extra["root"], where, ignore=shutil.ignore_patterns("cli", "failure-*", "preview.*"))
        target = where / seed.extra["target"].relative_to(seed.extra["root"])
        lut = where / "lut.ktx2"
        argv = ["preview", target, "-o", where / "p.png", "--lut", lut, "-q"]
        named = str(where)
    else:
        where.mkdir(parents=True)
        path = where / seed.path.name
        shutil.copyfile(seed.path, path)
        if name == "obj":
            argv = ["sdf", path, "-o", where / "out.ktx2", "--resolution", "8", "-q"]
        elif name == "manifest":
            for rel in ("hdri", "meshes"):
                shutil.copytree(tmp / rel, where / rel)
            argv = ["build", path, "--dry-run", "-q"]
        else:
            argv = ["info", path]
        named = str(path)
    return {"seed": seed.name, "case": case, "argv": list(map(str, argv)), "names": named, "message": message}


# ------------------------------------------------------------------------------------------------
# The tests


def _run_fuzzer(name: str, folder: Path, cases: int | None = None) -> dict:
    proc = subprocess.run([sys.executable, "-c", "import sys; from tests.test_fuzz import child_main; "
                           "child_main(*sys.argv[1:])", name, str(folder), str(cases or "")],
                          cwd=ROOT, capture_output=True, text=True,
                          timeout=CHILD_TIMEOUT * max(1, (cases or 0) / FUZZERS[name][2]))
    assert proc.returncode == 0 and proc.stdout.strip(), f"fuzzer {name} died:\n{proc.stdout}\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.fuzz
@pytest.mark.parametrize("name", list(FUZZERS))
def test_fuzz(name, tmp_path, fuzz_cases):
    result = _run_fuzzer(name, tmp_path, fuzz_cases)
    counts = ", ".join(f"{n} {outcome}" for outcome, n in sorted(result["outcomes"].items()))
    print(f"\nfuzz {name}: {result['cases']} cases in {result['seconds']} s ({counts}), slowest case "
          f"{result['slowest_case']} s, "
          f"peak allocation {100 * result['peak_of_budget']:.1f} % of the budget")
    failures = "\n".join(f"case {f['case']} ({f['seed']}; {', '.join(f['mutations'])}): {f['error']}"
                         for f in result["failures"])
    assert not result["failure_count"], f"{result['failure_count']} failing cases (files in {tmp_path}):\n{failures}"
    # Both outcomes occur: a fuzzer whose cases all fail to parse (or all parse) tests little.
    assert len(result["outcomes"]) >= 2 and min(result["outcomes"].values()) >= result["cases"] // 50, result
    assert result["cli"] or name == "state", "no rejected case kept for the command line"
    for kept in result["cli"]:
        proc = run_cli(*kept["argv"], cwd=tmp_path)
        what = f"case {kept['case']} ({kept['seed']}): envbake {' '.join(kept['argv'])}\n{proc.stderr}"
        assert proc.returncode in (1, 2), what
        assert "Traceback" not in proc.stderr, what
        line = proc.stderr.strip()
        assert "\n" not in line and line.startswith("envbake: error: " + kept["names"]), what
        if "-o" in kept["argv"]:
            assert not Path(kept["argv"][kept["argv"].index("-o") + 1]).exists(), what
