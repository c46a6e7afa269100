"""envbake.bvh (the linear BVH built on the device) and the vectorised OBJ reader of envbake.mesh:
the tree's invariants walked from the root, its lane data against brute-force sums, SDFs through it
against brute force, and the reader against trimesh on OBJ files of every form it takes."""

from __future__ import annotations

import re

import numpy as np
import pytest

from envbake import bvh as bvh_module
from envbake import mesh as mesh_module
from envbake import sdf
from envbake.errors import EnvbakeError, InputError
from envbake.layouts import EXPANSION, PACKET, WIDE
from envbake.mesh import from_arrays, load_mesh
from tests import meshes
from tests.reference import sdf as ref

trimesh = pytest.importorskip("trimesh")

F = WIDE.size
P = PACKET.size
W = bvh_module.WIDTH
REF, REAL, REACH_N = WIDE.row("ref"), PACKET.row("real"), WIDE.row("reach_n")


def _clustered():
    """A coarse sphere, a dense patch of 3000 small triangles and a lone far triangle: an unbalanced
    radix tree (bottom nodes of every size, packets straight under inner nodes)."""
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    rng = np.random.default_rng(7)
    centres = rng.uniform(-0.05, 0.05, (3000, 3)) + [1.5, 0.0, 0.0]
    patch = centres[:, None, :] + rng.normal(0.0, 0.004, (3000, 3, 3))
    lone = np.array([[[9.0, 9.0, 9.0], [9.5, 9.0, 9.0], [9.0, 9.5, 9.0]]])
    tris = np.concatenate([sphere.vertices[sphere.faces], patch, lone])
    return tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)


CASES = {
    "one triangle": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])),
    "five triangles": (trimesh.creation.box().vertices, trimesh.creation.box().faces[:5]),
    "sixty triangles": (trimesh.creation.icosphere(1).vertices, trimesh.creation.icosphere(1).faces[:60]),
    "clustered": _clustered(),
    "cad-part": tuple(meshes.arrays("cad-part")),
}


def _walk(bvh):
    """Every lane reached from the root: (node, lane, ref, the sorted triangles under it)."""
    wide = bvh.wide.reshape(-1, F, W)
    packets = bvh.packets.reshape(-1, P, W)
    real = packets[:, REAL] > 0
    starts = np.concatenate([[0], np.cumsum(real.sum(axis=1))])
    out, seen_nodes = [], []

    def under(node):
        seen_nodes.append(node)
        runs = []
        for lane in range(W):
            r = int(wide[node, REF].view(np.int32)[lane])
            if r == 0:
                continue
            run = np.arange(starts[~r], starts[~r + 1]) if r < 0 else under(r)
            out.append((node, lane, r, run))
            runs.append(run)
        return np.concatenate(runs)

    under(0)
    return out, seen_nodes


@pytest.mark.parametrize("name", CASES)
def test_tree_invariants(name):
    vertices, faces = CASES[name]
    bvh = bvh_module.build_bvh(vertices, faces)
    f = len(faces)
    wide = bvh.wide.reshape(-1, F, W)
    lanes, nodes = _walk(bvh)
    # every wide node reached once, every packet once, every triangle in exactly one packet
    assert sorted(nodes) == list(range(len(wide)))
    packet_refs = [~r for _, _, r, _ in lanes if r < 0]
    assert sorted(packet_refs) == list(range(len(bvh.packets) // (P * W)))
    leaf_runs = np.concatenate([run for _, _, r, run in lanes if r < 0])
    assert np.array_equal(np.sort(leaf_runs), np.arange(f))
    assert np.array_equal(np.sort(bvh.order), np.arange(f))
    np.testing.assert_array_equal(bvh.corners, np.asarray(vertices, np.float32)[np.asarray(faces)[bvh.order]])
    # the packets hold their triangles: corner a, and b - a, c - a from the float64 corners
    packets = bvh.packets.reshape(-1, P, W)
    tri64 = np.asarray(vertices, np.float64)[np.asarray(faces)[bvh.order]]
    for _, _, r, run in lanes:
        if r >= 0:
            continue
        k = len(run)
        assert 1 <= k <= W
        np.testing.assert_array_equal(packets[~r, PACKET.rows("a"), :k].T, tri64[run, 0].astype(np.float32))
        np.testing.assert_array_equal(packets[~r, PACKET.rows("ab"), :k].T,
                                      (tri64[run, 1] - tri64[run, 0]).astype(np.float32))
        np.testing.assert_array_equal(packets[~r, REAL], np.arange(W) < k)
    for node, lane, r, run in lanes:
        corners = bvh.corners[run].reshape(-1, 3)
        record = wide[node, :, lane]
        # the box holds every corner under the lane
        assert (record[WIDE.rows("lo")] <= corners.min(axis=0)).all()
        assert (record[WIDE.rows("hi")] >= corners.max(axis=0)).all()
        if record[REACH_N] >= 0:  # and the oriented box does too, in an orthonormal frame
            offset = corners.astype(np.float64) - record[WIDE.rows("centre")]
            n, u = record[WIDE.rows("n")].astype(np.float64), record[WIDE.rows("u")].astype(np.float64)
            np.testing.assert_allclose([n @ n, u @ u, n @ u], [1.0, 1.0, 0.0], atol=1e-6)
            reaches = (record[WIDE.row(f"reach_{axis}")] for axis in "nuv")
            for axis, reach in zip((n, u, np.cross(n, u)), reaches):
                assert (np.abs(offset @ axis) <= reach).all()
            assert len(run) <= bvh_module.ORIENTED_TRIANGLES
        else:
            assert len(run) > bvh_module.ORIENTED_TRIANGLES
        # a wide node whose lane 0 has no oriented box has none anywhere (kernels/sdf.cl tests lane 0)
        if wide[node, REACH_N, 0] < 0:
            assert (wide[node, REACH_N] < 0).all()


@pytest.mark.parametrize("name", ["clustered", "cad-part"])
def test_expansion_matches_brute_force_moments(name):
    vertices, faces = CASES[name]
    bvh = bvh_module.build_bvh(vertices, faces)
    expansion = bvh.expansion.reshape(-1, EXPANSION.size, W)
    tri64 = bvh.corners.astype(np.float64)  # the corners the device summed (float32)
    scale = float(np.abs(tri64).max())
    for node, lane, _, run in _walk(bvh)[0]:
        t = tri64[run]
        area_vec = 0.5 * np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        area = np.linalg.norm(area_vec, axis=1)
        centroid = t.mean(axis=1)
        centre = (area[:, None] * centroid).sum(axis=0) / area.sum()
        m = np.einsum("ti,tj->ij", area_vec, centroid - centre)
        e = expansion[node, :, lane].astype(np.float64)
        total = area.sum()
        np.testing.assert_allclose(e[EXPANSION.rows("centre")], centre, atol=1e-5 * scale)
        np.testing.assert_allclose(e[EXPANSION.rows("area")], area_vec.sum(axis=0), atol=1e-5 * total + 1e-12)
        np.testing.assert_allclose(e[EXPANSION.row("trace")], np.trace(m), atol=1e-4 * total * scale)
        np.testing.assert_allclose(e[EXPANSION.rows("m")], m.reshape(-1)[:8], atol=1e-4 * total * scale)
        # the radius bounds every corner: the far-field error bound needs it
        radius = e[EXPANSION.row("radius")]
        assert radius >= np.linalg.norm(t.reshape(-1, 3) - e[EXPANSION.rows("centre")], axis=1).max()


def test_parity_tree_bounds_its_leaves():
    vertices, faces = CASES["clustered"]
    bvh = bvh_module.build_bvh(vertices, faces, winding=False)
    assert bvh.expansion is None
    bounds = bvh.bounds.reshape(-1, 2, 4)
    start = bvh.leaf_start.astype(np.int64)
    assert start[0] == 0 and start[-1] == len(faces) and (np.diff(start) >= 1).all()
    tris = bvh.triangles.reshape(-1, 3, 4)[:, :, :3]
    for leaf in range(len(start) - 1):
        c = tris[start[leaf]:start[leaf + 1]].reshape(-1, 3)
        box = bounds[bvh.leaf_base + leaf]
        assert (box[0, :3] <= c.min(axis=0)).all() and (box[1, :3] >= c.max(axis=0)).all()
    for node in range(bvh.leaf_base):  # parents hold their children
        for child in (2 * node + 1, 2 * node + 2):
            assert (bounds[node, 0] <= bounds[child, 0]).all() and (bounds[node, 1] >= bounds[child, 1]).all()


def test_a_tree_deeper_than_the_kernels_walk_is_refused(monkeypatch):
    """The walks' stacks hold WIDE_LEVELS levels (1 + 7 entries a level); a deeper tree would overrun
    them, so the build refuses it with a message (the limit lowered here below the clustered case's
    depth; at the default the same build passes, as in the other tests)."""
    vertices, faces = CASES["clustered"]
    monkeypatch.setattr(bvh_module, "WIDE_LEVELS", 2)
    with pytest.raises(EnvbakeError, match=r"BVH is [3-9] levels deep, beyond the 2 the distance kernels walk"):
        bvh_module.build_bvh(vertices, faces)


def test_build_is_byte_identical_across_runs():
    vertices, faces = CASES["clustered"]
    a, b = bvh_module.build_bvh(vertices, faces), bvh_module.build_bvh(vertices, faces)
    for field in ("wide", "packets", "expansion", "corners", "order"):
        assert getattr(a, field).tobytes() == getattr(b, field).tobytes(), field


_EXACT: dict = {}   # (mesh, grid) -> brute-force distances at the voxel centres, shared by the signs


@pytest.mark.slow
@pytest.mark.parametrize("name, sign", [("clustered", "winding"), ("clustered", "parity"), ("cad-part", "winding")])
def test_sdf_through_the_device_bvh_is_exact(name, sign):
    vertices, faces = CASES[name]
    mesh = from_arrays(vertices, faces)
    options = sdf.SdfOptions(resolution=24, format="r32f", sign=sign)
    volume, grid = sdf.bake(mesh, options)
    again, _ = sdf.bake(mesh, options)
    assert volume.tobytes() == again.tobytes()
    nx, ny, nz = grid.dims
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    points = grid.centres(np.stack([i, j, k], axis=-1)).reshape(-1, 3)
    tris = mesh.vertices[mesh.faces]
    key = (name, points.tobytes())
    if key not in _EXACT:
        _EXACT[key] = ref.distance(points, tris)
    exact = _EXACT[key]
    diag = float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))
    assert np.abs(np.abs(volume.reshape(-1)) - exact).max() <= 1e-5 * diag
    if name == "cad-part":  # watertight: the sign is the exact winding number's wherever it is clear
        w = ref.winding_number(points, tris)
        clear = np.abs(np.abs(w) - 0.5) > 0.1
        assert ((volume.reshape(-1) < 0) == (np.abs(w) > 0.5))[clear].all()


# -- the OBJ reader ---------------------------------------------------------------------------------

def _obj(rng, forms, crlf=False, trailing_newline=True):
    """An icosphere's 320 triangles, scaled at random, with face records in the `forms` in turn,
    the records a reader skips, and a quad and a hexagon (which trimesh and we fan alike)."""
    sphere = trimesh.creation.icosphere(2)
    v = sphere.vertices * rng.uniform(0.5, 2.0)
    lines = ["# generated", "o ball"] + [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in v]
    lines += ["v 5 0 0", "v 6 0 0", "v 6 1 0", "v 5 1 0"]  # a quad's corners, then a hexagon's
    lines += [f"v {7 + np.cos(t):.17g} {np.sin(t):.17g} 0" for t in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    lines += ["vt 0.5 0.5", "vn 0 0 1", "s off"]
    nv = len(v) + 10
    for n, (a, b, c) in enumerate(sphere.faces):
        form = forms[n % len(forms)]
        if form == "plain":
            lines.append(f"f {a + 1} {b + 1} {c + 1}")
        elif form == "v/vt/vn":
            lines.append(f"f {a + 1}/1/1 {b + 1}/1/1\t{c + 1}/1/1")
        elif form == "v//vn":
            lines.append(f"f {a + 1}//1 {b + 1}//1 {c + 1}//1")
        elif form == "v/vt":
            lines.append(f"f {a + 1}/1 {b + 1}/1 {c + 1}/1")
        elif form == "negative":
            lines.append(f"f {a - nv} {b - nv} {c - nv}")
        elif form == "comment":
            lines.append(f"f {a + 1} {b + 1} {c + 1} # face {n}")
    lines += ["f -10 -9 -8 -7", "f " + " ".join(str(nv - 5 + k) for k in range(6)), "", "# end"]
    text = ("\r\n" if crlf else "\n").join(lines)
    return text + ("\r\n" if crlf else "\n") if trailing_newline else text


FORMS = {
    "plain": (["plain"], {}),
    "slashes": (["v/vt/vn", "v//vn", "v/vt"], {}),
    "negative indices": (["negative", "plain"], {}),
    "trailing comments, crlf": (["comment", "plain"], {"crlf": True}),
    "no trailing newline": (["plain", "v//vn"], {"trailing_newline": False}),
}


@pytest.mark.parametrize("name", FORMS)
def test_fast_obj_reader_matches_trimesh(name, tmp_path):
    forms, kw = FORMS[name]
    path, stripped = tmp_path / "m.obj", tmp_path / "stripped.obj"
    text = _obj(np.random.default_rng(len(name)), forms, **kw)
    path.write_text(text, newline="")
    stripped.write_text(re.sub(r"#[^\n]*", "", text), newline="")  # trimesh fails on a comment after a face
    plain = mesh_module._read_plain_obj(path)
    assert plain is not None  # the fast path took it
    vertices, faces = plain
    loaded = trimesh.load(str(stripped), process=False, force="mesh")
    # the same triangles, corner for corner, in the same order (trimesh may drop or reorder vertices)
    np.testing.assert_array_equal(vertices[faces], np.asarray(loaded.vertices)[np.asarray(loaded.faces)])
    assert load_mesh(path).report["triangles"] == len(faces)


@pytest.mark.parametrize("text, problem", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", "a face refers to a vertex that does not exist"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "a face refers to a vertex that does not exist"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/2/3 2/1/1 0/1/1\n", "line 4: face index 0"),
])
def test_fast_obj_reader_refuses_bad_indices(tmp_path, text, problem):
    path = tmp_path / "m.obj"
    path.write_text(text)
    with pytest.raises(InputError, match=problem) as err:
        load_mesh(path)
    assert str(err.value).startswith(str(path))


@pytest.mark.parametrize("text", [
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n",     # not an integer
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 x/1\n",  # nor this
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",          # a face of two corners
])
def test_fast_obj_reader_hands_odd_faces_to_trimesh(tmp_path, text):
    path = tmp_path / "m.obj"
    path.write_text(text)
    assert mesh_module._read_plain_obj(path) is None


# -- defects the fuzzers (test_fuzz.py) found, each on a file made by hand, failing before its fix ----

@pytest.mark.parametrize("text,problem", [
    ("v 0 0\nv 1 0 0 5\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n", "line 1: a vertex needs x, y and z"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4: face index 0"),
    ("v 0 0\nv 1 0\nv 0 1\nusemap x\nf 1 2 3\n", "vertices have 2 coordinates"),   # usemap: trimesh reads it
], ids=["misaligned coordinates", "index 0", "two coordinates through trimesh"])
def test_obj_vertices_need_three_coordinates_and_indices_start_at_1(tmp_path, text, problem):
    """Six numbers over two `v` lines made two vertices of three (the count was checked in total);
    index 0 went to trimesh, which read it as some vertex; trimesh's 2-column vertices crashed."""
    from envbake.errors import InputError
    from envbake.mesh import load_mesh

    (tmp_path / "m.obj").write_text(text)
    with pytest.raises(InputError, match=problem) as err:
        load_mesh(tmp_path / "m.obj")
    assert str(err.value).startswith(str(tmp_path / "m.obj"))
