"""envbake sdf: exact distances and winding-number sign against brute force and closed forms."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envbake import containers, sdf
from envbake import mesh as mesh_module
from envbake.errors import InputError, OptionError
from envbake.mesh import from_arrays, load_mesh
from tests import meshes
from tests.conftest import run_cli
from tests.reference import sdf as ref

trimesh = pytest.importorskip("trimesh")

MESHES = list(meshes.NAMES)  # Spot and stand-ins for the bunny, teapot, Suzanne, fandisk, a genus-1 shape
R32 = sdf.SdfOptions(format="r32f")


def _mesh(name):
    return meshes.load(name)


def _all_centres(grid):
    nx, ny, nz = grid.dims
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return grid.centres(np.stack([i, j, k], axis=-1))  # (nz, ny, nx, 3)


def _diag(grid):
    return float(np.linalg.norm(np.subtract(grid.bounds_max, grid.bounds_min)))


def _bake(mesh, **kw):
    return sdf.bake(mesh, sdf.SdfOptions(**{"format": "r32f", **kw}))


# -- the reference itself, on closed forms --------------------------------------------------------

def test_reference_point_triangle_closed_forms():
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    points = np.array([[0.2, 0.2, 0.7],    # above the face: height
                       [-1.0, -1.0, 0.0],  # beyond vertex a
                       [0.5, -2.0, 1.0],   # beyond edge ab
                       [1.0, 1.0, 0.0]])   # beyond edge bc, in plane
    expect = [0.7, np.sqrt(2.0), np.sqrt(5.0), np.sqrt(0.5)]
    np.testing.assert_allclose(ref.point_triangle_distance(points, tri)[:, 0], expect, rtol=1e-12)


def test_reference_cube_distance_and_winding():
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.5))
    tri = box.vertices[box.faces]
    rng = np.random.default_rng(3)
    p = rng.uniform(-2.0, 2.0, (400, 3))
    exact = ref.box_sdf(p, (1.0, 0.5, 0.75))
    np.testing.assert_allclose(ref.distance(p, tri), np.abs(exact), atol=1e-12)
    w = ref.winding_number(p, tri)
    np.testing.assert_allclose(w, (exact < 0).astype(float), atol=1e-9)
    # one face of a cube seen from its centre: 1/6 of the sphere
    cube = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    top = cube.vertices[cube.faces][cube.face_normals[:, 2] > 0.5]
    assert ref.winding_number(np.zeros((1, 3)), top)[0] == pytest.approx(1 / 6, abs=1e-12)


# -- analytic shapes ------------------------------------------------------------------------------

@pytest.mark.slow
def test_box_matches_closed_form():
    half = np.array([0.5, 0.3, 0.4])
    box = trimesh.creation.box(extents=2 * half)
    volume, grid = _bake(from_arrays(box.vertices, box.faces), resolution=40)
    exact = ref.box_sdf(_all_centres(grid), half)
    assert np.abs(volume - exact).max() <= 1e-4 * _diag(grid)
    assert grid.dims == (40, 22 + 4, 29 + 4)  # H = 1/36: ceil(0.6 / H), ceil(0.8 / H) plus padding


@pytest.mark.parametrize("resolution", [5, 8])
def test_coarse_box_grid(resolution):
    # so coarse that no sub-brick is left to decide by its corners
    half = np.array([0.5, 0.3, 0.4])
    box = trimesh.creation.box(extents=2 * half)
    volume, grid = _bake(from_arrays(box.vertices, box.faces), resolution=resolution)
    exact = ref.box_sdf(_all_centres(grid), half)
    assert np.abs(volume - exact).max() <= 1e-4 * _diag(grid)


@pytest.mark.slow
@pytest.mark.parametrize("sign", ["winding", "parity"])
def test_sphere_and_torus_within_faceting_error(sign):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=64, minor_sections=32)
    for shape, exact_fn in ((sphere, lambda p: ref.sphere_sdf(p, 1.0)),
                            (torus, lambda p: ref.torus_sdf(p, 1.0, 0.35))):
        mesh = from_arrays(shape.vertices, shape.faces)
        volume, grid = _bake(mesh, resolution=40, sign=sign)
        # Faceting error: how far the mesh's own surface strays from the shape (face centres sag most).
        centres = shape.vertices[shape.faces].mean(axis=1)
        facet = np.abs(exact_fn(centres)).max()
        exact = exact_fn(_all_centres(grid))
        err = np.abs(volume - exact)
        assert err.max() <= 1.05 * facet + 1e-4 * _diag(grid), (err.max(), facet)
        clear = np.abs(exact) > facet + 1e-6
        assert ((volume < 0) == (exact < 0))[clear].all()


# -- the six test meshes against brute force ------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", MESHES)
def test_mesh_against_brute_force(name):
    mesh = _mesh(name)
    volume, grid = _bake(mesh, resolution=32)
    nx, ny, nz = grid.dims
    rng = np.random.default_rng(7)
    count = int(np.clip(3e6 / mesh.report["triangles"], 90, 600))  # brute force stays a few seconds
    idx = np.stack([rng.integers(0, n, count) for n in (nx, ny, nz)], axis=-1)
    # plus voxels within two voxels of the surface, where distance and sign are hardest
    near = np.argwhere(np.abs(volume) < 2 * grid.voxel_size)[:, ::-1]
    idx = np.concatenate([idx, near[rng.choice(len(near), min(len(near), count // 3), replace=False)]])
    points = grid.centres(idx)
    tri = mesh.vertices[mesh.faces]
    exact = ref.distance(points, tri)
    got = volume[idx[:, 2], idx[:, 1], idx[:, 0]]
    assert np.abs(np.abs(got) - exact).max() <= 1e-4 * _diag(grid)
    w = ref.winding_number(points, tri)
    far = exact > 0.5 * grid.voxel_size
    agree = ((got < 0) == (np.abs(w) > 0.5))[far].mean()
    assert agree >= 0.999, agree


@pytest.mark.slow
def test_sign_of_every_voxel_against_exact_winding_number():
    # Every voxel, not a sample: most are decided by their brick's or sub-brick's corners.
    mesh = _mesh("nonmanifold-head")
    volume, grid = _bake(mesh, resolution=36)
    points = _all_centres(grid).reshape(-1, 3)
    tri = mesh.vertices[mesh.faces]
    w = ref.winding_number(points, tri).reshape(volume.shape)
    far = np.abs(volume) > 0.5 * grid.voxel_size
    assert ((volume < 0) == (np.abs(w) > 0.5))[far].mean() >= 0.999


@pytest.mark.parametrize("name", ["spot", "sphere"])
def test_lipschitz_on_watertight_meshes(name):
    if name == "sphere":
        s = trimesh.creation.icosphere(subdivisions=3)
        mesh = from_arrays(s.vertices, s.faces)
    else:
        mesh = _mesh(name)
    assert mesh.report["watertight"]
    volume, grid = _bake(mesh, resolution=40)
    bound = grid.voxel_size * (1 + 1e-5) + 1e-6 * _diag(grid)
    for axis in range(3):
        assert np.abs(np.diff(volume, axis=axis)).max() <= bound


def test_parity_agrees_with_winding_on_watertight_mesh():
    mesh = _mesh("spot")
    winding, _ = _bake(mesh, resolution=32, sign="winding")
    parity, grid = _bake(mesh, resolution=32, sign="parity")
    unsigned, _ = _bake(mesh, resolution=32, sign="none")
    assert (unsigned >= 0).all() and np.array_equal(np.abs(winding), unsigned)
    far = unsigned > 0.5 * grid.voxel_size
    assert ((winding < 0) == (parity < 0))[far].mean() >= 0.999


def test_grid_layout_and_voxel_size():
    box = trimesh.creation.box(extents=(4.0, 2.0, 1.0))
    box.apply_translation((10.0, -3.0, 2.0))
    mesh = from_arrays(box.vertices, box.faces)
    volume, grid = sdf.bake(mesh, sdf.SdfOptions(voxel_size=0.25, padding=3, format="r32f"))
    assert grid.dims == (16 + 6, 8 + 6, 4 + 6) and volume.shape == (10, 14, 22)
    np.testing.assert_allclose(grid.origin, (8.0 - 0.75, -4.0 - 0.75, 1.5 - 0.75))
    # voxel (i, j, k) = volume[k, j, i] sits at origin + (i + 0.5, j + 0.5, k + 0.5) * H
    i, j, k = 2, 5, 7
    p = grid.centres([i, j, k])
    assert volume[k, j, i] == pytest.approx(ref.box_sdf(p - (10.0, -3.0, 2.0), (2.0, 1.0, 0.5)), abs=1e-5)


# -- files, formats, errors -----------------------------------------------------------------------

def _suzanne_or_box(tmp_path):
    return meshes.obj_path("nonmanifold-head", tmp_path)  # Suzanne's stand-in


@pytest.mark.parametrize("fmt", ["r16f", "r32f", "r8"])
def test_written_volume_reads_back(tmp_path, fmt):
    source = _suzanne_or_box(tmp_path)
    out = tmp_path / f"s_{fmt}.ktx2"
    result = sdf.sdf(source, out, sdf.SdfOptions(resolution=24, format=fmt))
    side = json.loads((tmp_path / f"s_{fmt}.ktx2.json").read_text())
    for key in ("dims", "origin", "voxel_size", "bounds_min", "bounds_max", "units", "negative_inside",
                "sign_method", "encoding", "min_value", "max_value", "mesh", "envbake_version"):
        assert key in side
    for key in ("triangles", "watertight", "winding_consistent", "degenerate_skipped"):
        assert key in side["mesh"]
    back = containers.read(out)
    stored = back.levels[0][..., 0]
    assert back.kind == "3d" and stored.shape == result.volume.shape[:3]
    h = side["voxel_size"]
    if fmt == "r32f":
        assert np.array_equal(stored, result.volume)
    elif fmt == "r16f":
        np.testing.assert_allclose(stored, result.volume, rtol=2 ** -11, atol=2 ** -24)
    else:
        decoded = stored * side["encoding"]["scale"] + side["encoding"]["bias"]
        band = np.abs(result.volume) < 4 * h
        assert np.abs(decoded - result.volume)[band].max() <= 0.5 / 255 * 8 * h + 1e-7
        assert side["encoding"]["scale"] == pytest.approx(8 * h)


def test_raw_and_dds_containers(tmp_path):
    source = _suzanne_or_box(tmp_path)
    result = sdf.sdf(source, tmp_path / "v.raw", sdf.SdfOptions(resolution=20, format="r32f"))
    nx, ny, nz = result.grid.dims
    raw = np.fromfile(tmp_path / "v.raw", "<f4").reshape(nz, ny, nx)
    assert np.array_equal(raw, result.volume)
    side = json.loads((tmp_path / "v.raw.json").read_text())
    assert side["dims"] == [nx, ny, nz] and side["container"] == "raw"
    sdf.sdf(source, tmp_path / "v.dds", sdf.SdfOptions(resolution=20))
    back = containers.read(tmp_path / "v.dds")
    assert back.kind == "3d" and (back.width, back.height, back.depth) == (nx, ny, nz)


def test_same_input_same_bytes(tmp_path):
    source = _suzanne_or_box(tmp_path)
    for name in ("a.ktx2", "b.ktx2"):
        run_cli("sdf", source, "-o", tmp_path / name, "--resolution", 28, "--quiet", check=0)
    assert (tmp_path / "a.ktx2").read_bytes() == (tmp_path / "b.ktx2").read_bytes()


def test_cli_reports_open_edges(tmp_path):
    source = meshes.obj_path("open-union", tmp_path)  # the teapot's stand-in
    proc = run_cli("sdf", source, "-o", tmp_path / "t.ktx2", "--resolution", 16, check=0)
    welded = trimesh.load(str(source), force="mesh")  # trimesh merges vertices by position
    open_edges = len(trimesh.grouping.group_rows(welded.edges_sorted, require_count=1))
    assert f"{open_edges} open edges" in proc.stderr and f"{len(welded.faces)} triangles" in proc.stderr


def test_gltf_scene_is_flattened_with_transforms(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1)), node_name="a",
                       transform=trimesh.transformations.translation_matrix((5, 0, 0)))
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1)), node_name="b",
                       transform=trimesh.transformations.translation_matrix((-5, 0, 0)))
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.report["triangles"] == 24 and mesh.report["watertight"]
    np.testing.assert_allclose(mesh.vertices[mesh.faces].reshape(-1, 3).min(axis=0), (-5.5, -0.5, -0.5))
    np.testing.assert_allclose(mesh.vertices[mesh.faces].reshape(-1, 3).max(axis=0), (5.5, 0.5, 0.5))


@pytest.mark.parametrize("name", MESHES)
def test_plain_obj_reader_matches_trimesh(name, tmp_path):
    path = meshes.obj_path(name, tmp_path)
    vertices, faces = mesh_module._read_plain_obj(path)
    loaded = trimesh.load(str(path), process=False, force="mesh")
    ours, theirs = vertices[faces], np.asarray(loaded.vertices)[np.asarray(loaded.faces)]
    assert ours.shape == theirs.shape
    # the same triangles, each with the same corner order (orientation), in any order
    assert np.array_equal(np.unique(ours.reshape(-1, 9), axis=0), np.unique(theirs.reshape(-1, 9), axis=0))


@pytest.mark.parametrize("text, plain", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1/1/1  2/2/2\t3/3/3\nf 2//2 4//4 3//3\n", True),
    ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\ng side\nf 1/1 2/1 3/1 4/1\n", True),
    ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv -1 0.5 0\nf 1 2 3 4 5\n", True),
    ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n", True),   # relative indices
    ("v 0 0 0 1\nv 1 0 0 1\nv 1 1 0 1\nv 0 1 0 1\nf 1 2 3 4\n", False),  # w column
])
def test_obj_fast_path_or_trimesh_same_triangles(tmp_path, text, plain):
    path = tmp_path / "m.obj"
    path.write_text(text)
    assert (mesh_module._read_plain_obj(path) is not None) == plain
    mesh = load_mesh(path)
    loaded = trimesh.load(str(path), process=False, force="mesh")
    ours = mesh.vertices[mesh.faces]
    theirs = np.asarray(loaded.vertices)[np.asarray(loaded.faces)]
    assert np.array_equal(np.unique(ours.reshape(-1, 9), axis=0), np.unique(theirs.reshape(-1, 9), axis=0))


def test_degenerate_faces_are_skipped_and_counted():
    box = trimesh.creation.box()
    faces = np.vstack([box.faces, [[0, 0, 1], [0, 1, 1]]])
    mesh = from_arrays(box.vertices, faces)
    assert mesh.report["degenerate_skipped"] == 2 and mesh.report["triangles"] == 12


@pytest.mark.parametrize("content, problem", [
    ("", "no triangles"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN"),
])
def test_bad_meshes_exit_1_and_write_nothing(tmp_path, content, problem):
    source = tmp_path / "bad.obj"
    source.write_text(content)
    out = tmp_path / "bad_sdf.ktx2"
    proc = run_cli("sdf", source, "-o", out, check=1)
    line = proc.stderr.strip().splitlines()[-1]
    assert "bad.obj" in line and problem.lower() in line.lower()
    assert not any(tmp_path.glob("bad_sdf*")) and not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_unreadable_ply_exits_1(tmp_path):
    source = tmp_path / "bad.ply"
    source.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n\x01")
    proc = run_cli("sdf", source, "-o", tmp_path / "bad.ktx2", check=1)
    assert "bad.ply: cannot read the mesh" in proc.stderr
    assert not (tmp_path / "bad.ktx2").exists()


def test_single_triangle_stl_unsigned_distance(tmp_path):
    source = tmp_path / "tri.stl"
    source.write_text("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
                      "endloop\nendfacet\nendsolid t\n")
    result = sdf.sdf(source, tmp_path / "tri.raw", sdf.SdfOptions(resolution=12, sign="none", format="r32f"))
    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    exact = ref.distance(_all_centres(result.grid).reshape(-1, 3), tri)
    assert np.abs(result.volume.reshape(-1) - exact).max() <= 1e-6
    assert result.manifest["mesh"]["open_edges"] == 3 and result.manifest["negative_inside"] is False


def test_too_many_voxels_is_a_usage_error(tmp_path):
    source = _suzanne_or_box(tmp_path)
    proc = run_cli("sdf", source, "-o", tmp_path / "x.ktx2", "--resolution", 1000, check=2)  # > 512^3
    assert "GiB" in proc.stderr and "--max-voxels" in proc.stderr
    assert not (tmp_path / "x.ktx2").exists()
    with pytest.raises(OptionError):
        sdf.bake(from_arrays(*_box_arrays()), sdf.SdfOptions(resolution=64, max_voxels=1000))


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError):
        load_mesh(tmp_path / "nope.obj")


def _box_arrays():
    b = trimesh.creation.box()
    return b.vertices, b.faces


# -- extreme but valid scales: exact distances, and nothing non-finite in any file ---------------

EXTREMES = {"tiny": (1e-30, 0.0), "huge": (1e30, 0.0), "far": (1.0, 1e7)}  # (scale, offset)


def _sphere_arrays(scale, offset):
    s = trimesh.creation.icosphere(subdivisions=1)  # 80 faces: brute force over every voxel is quick
    return s.vertices * scale + offset, s.faces


def _signed_reference(points, tri):
    """Brute-force signed distance: exact distance, negative where the exact winding number > 0.5."""
    d = ref.distance(points, tri)
    return np.where(ref.winding_number(points, tri) > 0.5, -d, d)


def _all_finite(value) -> bool:
    """Whether every number in a parsed JSON document is finite."""
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_all_finite(v) for v in value)
    return not isinstance(value, float) or np.isfinite(value)


@pytest.mark.parametrize("sign", ["winding", "parity"])
@pytest.mark.parametrize("case", EXTREMES)
def test_extreme_scales_against_brute_force(case, sign):
    # The kernels work in float32: at 1e30 squared distances overflowed it (NaN volume), at 1e-30
    # they underflowed (distances off by 30 % of the grid); far from the origin the float32 voxel
    # centres would be a whole unit apart without the local frame.
    scale, offset = EXTREMES[case]
    vertices, faces = _sphere_arrays(scale, offset)
    volume, grid = _bake(from_arrays(vertices, faces), resolution=18, sign=sign)
    assert np.isfinite(volume).all()
    assert all(np.isfinite(v) for v in (*grid.origin, grid.voxel_size, *grid.bounds_min, *grid.bounds_max))
    exact = _signed_reference(_all_centres(grid).reshape(-1, 3), vertices[faces]).reshape(volume.shape)
    err = np.abs(volume - exact)
    assert err.max() <= 1e-4 * _diag(grid), err.max() / _diag(grid)
    np.testing.assert_allclose(grid.voxel_size, scale * 2.0 / 14, rtol=1e-6)  # 2 units over 18 - 2P voxels


def _write_obj(path, vertices, faces):
    with open(path, "w") as f:
        f.writelines(f"v {x!r} {y!r} {z!r}\n" for x, y, z in vertices.tolist())  # repr: float64 exactly
        f.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces.tolist())


@pytest.mark.slow
@pytest.mark.parametrize("case", EXTREMES)
def test_cli_extreme_meshes_write_finite_exact_files(tmp_path, case):
    scale, offset = EXTREMES[case]
    vertices, faces = _sphere_arrays(scale, offset)
    source = tmp_path / f"{case}.obj"
    _write_obj(source, vertices, faces)
    exact = None
    for fmt in ("r16f", "r32f", "r8"):
        out = tmp_path / f"{case}_{fmt}.ktx2"
        proc = run_cli("sdf", source, "-o", out, "--format", fmt, "--resolution", 16, check=0)
        assert "warning" not in proc.stderr.lower() and "nan" not in proc.stdout.lower(), proc.stderr
        side = json.loads(out.with_name(out.name + ".json").read_text())
        assert _all_finite(side), side
        stored = containers.read(out).levels[0][..., 0]
        assert np.isfinite(stored).all()
        enc = side["encoding"]
        decoded = stored.astype(np.float64) * enc["scale"] + enc["bias"]
        grid = sdf.Grid(tuple(side["dims"]), tuple(side["origin"]), side["voxel_size"],
                        tuple(side["bounds_min"]), tuple(side["bounds_max"]))
        if exact is None:  # the same grid for every format
            exact = _signed_reference(_all_centres(grid).reshape(-1, 3), vertices[faces]).reshape(decoded.shape)
        h, tol = grid.voxel_size, 1e-4 * _diag(grid)
        if fmt == "r8":  # the ±4-voxel band, clamped beyond it
            assert np.abs(decoded - np.clip(exact, -4 * h, 4 * h)).max() <= 0.5 / 255 * 8 * h + tol
        else:  # half: 11 significant bits; r32f: exact
            rel = 2.0 ** -11 if fmt == "r16f" else 0.0
            assert (np.abs(decoded - exact) <= rel * np.abs(exact) + tol).all(), enc
            # mesh units where they fit the format; else a power of two near the voxel size (an exact decode)
            fits = fmt == "r32f" or (np.abs(exact).max() < 65504 and h >= 2.0 ** -14)
            assert enc["scale"] == 1.0 if fits else (enc["scale"] <= h < 2 * enc["scale"]
                                                     and np.log2(enc["scale"]).is_integer())
        assert side["min_value"] == pytest.approx(exact.min(), rel=1e-3, abs=tol)


def test_r16f_stores_a_power_of_two_unit_where_mesh_units_overflow():
    # A building modelled in millimetres: distances beyond half's 65504 were clamped to it.
    box = trimesh.creation.box(extents=(4e5, 2e5, 2e5))
    mesh = from_arrays(box.vertices, box.faces)
    volume, grid = _bake(mesh, resolution=24)
    assert np.abs(volume).max() > 65504
    stored, enc = sdf._encode(volume, "r16f", grid.voxel_size)
    assert enc["scale"] == 16384.0 and enc["bias"] == 0.0  # H = 4e5 / 20 = 2e4
    half = np.asarray(stored, np.float32).astype(np.float16)
    np.testing.assert_allclose(half.astype(np.float64) * enc["scale"], volume, rtol=2 ** -11, atol=1e-3)
    # a grid longer than half's range even counted in voxels is refused, naming the format that fits
    with pytest.raises(OptionError, match="r32f"):
        sdf._encode(np.array([[[0.5, 7e4]]], np.float32), "r16f", 1.0)


@pytest.mark.parametrize("scale, problem", [(1e39, "coordinates reach"), (1e-37, "voxel size")])
def test_beyond_float32_is_refused_without_files(tmp_path, scale, problem):
    vertices, faces = _sphere_arrays(scale, 0.0)
    source, out = tmp_path / "extreme.obj", tmp_path / "extreme.ktx2"
    _write_obj(source, vertices, faces)
    proc = run_cli("sdf", source, "-o", out, check=1)
    line = proc.stderr.strip().splitlines()[-1]
    assert "extreme.obj" in line and problem in line and "warning" not in proc.stderr.lower(), proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["extreme.obj"]


def test_huge_coordinates_give_no_numpy_warnings():
    import warnings

    vertices, faces = _sphere_arrays(1e300, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow in the degenerate-face check was a RuntimeWarning
        mesh = from_arrays(vertices, faces)
        assert mesh.report["triangles"] == 80 and mesh.report["degenerate_skipped"] == 0
        with pytest.raises(InputError, match="coordinates reach 1e"):
            sdf.bake(mesh, R32)
        tiny = from_arrays(*_sphere_arrays(1e-300, 0.0))  # its cross products underflowed to 0
        assert tiny.report["triangles"] == 80 and tiny.report["degenerate_skipped"] == 0


@pytest.mark.parametrize("text", ["v inf 0 0", "v 0 -inf 0", "v 0 0 1e999", "v 0 NaN 0"])
def test_non_finite_obj_coordinates_exit_1(tmp_path, text):
    source = tmp_path / "bad.obj"
    source.write_text(f"v 0 0 0\n{text}\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
    proc = run_cli("sdf", source, "-o", tmp_path / "bad.ktx2", check=1)
    line = proc.stderr.strip().splitlines()[-1]
    assert "bad.obj" in line and "NaN or infinite" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.obj"]
