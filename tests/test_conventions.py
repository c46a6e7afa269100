"""The direction conventions (envbake.cube and kernels/common.h) against tests/data/conventions.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envbake import cube

from .conftest import DATA


@pytest.fixture(scope="module")
def vectors():
    return json.loads((DATA / "conventions.json").read_text())["vectors"]


def test_equirect_mapping(vectors):
    for vec in vectors:
        d = np.array(vec["direction"]) / np.linalg.norm(vec["direction"])
        u, v = cube.direction_to_equirect(d)
        if vec["face_name"] == "-X":  # on the seam: u = 0 and u = 1 are the same meridian
            assert min(abs(u - vec["u"]), abs(u + 1 - vec["u"]), abs(u - 1 - vec["u"])) < 1e-5
        else:
            assert u == pytest.approx(vec["u"], abs=1e-5), vec
        assert v == pytest.approx(vec["v"], abs=1e-5), vec
        back = cube.equirect_direction(vec["u"], vec["v"])
        np.testing.assert_allclose(back, d, atol=2e-5)


def test_cube_face_table(vectors):
    for vec in vectors:
        face, s, t = cube.direction_to_face(np.array(vec["direction"]))
        assert int(face) == vec["face"], vec
        assert s == pytest.approx(vec["s"], abs=1e-5), vec
        assert t == pytest.approx(vec["t"], abs=1e-5), vec
        d = cube.face_direction(vec["face"], vec["s"], vec["t"])
        np.testing.assert_allclose(d / np.linalg.norm(d), np.array(vec["direction"]) / np.linalg.norm(vec["direction"]),
                                   atol=2e-5)


def test_texel_solid_angles_cover_the_sphere():
    for n in (1, 2, 7, 64):
        omega = cube.texel_solid_angles(n)
        assert 6 * omega.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    # corner texels are smaller than centre texels, by the gnomonic projection's 3^(3/2) at the limit
    omega = cube.texel_solid_angles(256)
    assert omega[128, 128] / omega[0, 0] == pytest.approx(3 ** 1.5, rel=0.02)


@pytest.mark.slow
def test_kernel_twin_agrees(tmp_path):
    """kernels/common.h's face_dir / dir_to_face / equirect mapping give what envbake.cube gives."""
    import pyopencl as cl

    from envbake import runtime

    rt = runtime.get()
    src = runtime.load_source("common.h") + """
    __kernel void probe(__global const float *dirs, __global float *out) {
        int g = get_global_id(0);
        float3 d = (float3)(dirs[3 * g], dirs[3 * g + 1], dirs[3 * g + 2]);
        float s, t;
        int face = dir_to_face(d, &s, &t);
        float2 uv = dir_to_equirect(normalize(d));
        float3 back = normalize(face_dir(face, 2.0f * s - 1.0f, 2.0f * t - 1.0f));
        out[8 * g] = face; out[8 * g + 1] = s; out[8 * g + 2] = t; out[8 * g + 3] = uv.x; out[8 * g + 4] = uv.y;
        out[8 * g + 5] = back.x; out[8 * g + 6] = back.y; out[8 * g + 7] = back.z;
    }"""
    prg = cl.Program(rt.context, src).build()
    rng = np.random.default_rng(7)
    dirs = rng.normal(size=(4096, 3)).astype(np.float32)
    out = np.empty((4096, 8), np.float32)
    buf = rt.empty(out.nbytes)
    cl.Kernel(prg, "probe")(rt.queue, (4096,), None, rt.to_device(dirs), buf)
    cl.enqueue_copy(rt.queue, out, buf)
    face, s, t = cube.direction_to_face(dirs)
    u, v = cube.direction_to_equirect(dirs / np.linalg.norm(dirs, axis=1, keepdims=True))
    assert np.array_equal(out[:, 0].astype(int), face)
    np.testing.assert_allclose(out[:, 1], s, atol=1e-5)
    np.testing.assert_allclose(out[:, 2], t, atol=1e-5)
    np.testing.assert_allclose(out[:, 3], u, atol=1e-5)
    np.testing.assert_allclose(out[:, 4], v, atol=1e-5)
    np.testing.assert_allclose(out[:, 5:], dirs / np.linalg.norm(dirs, axis=1, keepdims=True), atol=1e-5)
