"""OpenVDB's mesh to level set, for bench/bench_vdb.py: run by the system python (/usr/bin/python3)
with Debian's python3-openvdb, never with envbake's environment.

    /usr/bin/python3 bench/openvdb_level_set.py MESH.obj H TX TY TZ HALF_WIDTH OUT.vdb [--half OUT_HALF.vdb]
        [--dump ACTIVE.npz]

Reads the OBJ (v and f records; polygons as fans), converts it with
FloatGrid.createLevelSetFromPolygons at voxel size H with the index-to-world translation (TX, TY,
TZ) (envbake's first voxel centre, so both grids' voxels coincide) and half-width HALF_WIDTH, and
writes OUT.vdb (OpenVDB's default compression). --half also writes it with saveFloatAsHalf;
--dump saves every active voxel (index, value) for the bench's error figures. Prints one JSON
line: the conversion's and the write's seconds, active voxels, leaves.
"""

import json
import sys
import time

import numpy as np
import pyopenvdb as vdb


def read_obj(path):
    vertices, faces = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                ids = [int(t.split("/")[0]) for t in line.split()[1:]]
                ids = [i - 1 if i > 0 else len(vertices) + i for i in ids]
                faces += [(ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1)]
    return np.array(vertices, np.float32), np.array(faces, np.uint32)


def main(argv):
    obj, h, tx, ty, tz, half_width, out = argv[:7]
    options = dict(zip(argv[7::2], argv[8::2]))
    points, triangles = read_obj(obj)
    transform = vdb.createLinearTransform(voxelSize=float(h))
    transform.translate((float(tx), float(ty), float(tz)))
    start = time.perf_counter()
    grid = vdb.FloatGrid.createLevelSetFromPolygons(points, triangles=triangles, transform=transform,
                                                    halfWidth=float(half_width))
    converted = time.perf_counter()
    grid.name = "surface"
    vdb.write(out, grids=[grid])
    written = time.perf_counter()
    if "--half" in options:
        grid.saveFloatAsHalf = True
        vdb.write(options["--half"], grids=[grid])
        grid.saveFloatAsHalf = False
    if "--dump" in options:
        coords, values = [], []
        for item in grid.citerOnValues():
            if item["count"] == 1:
                coords.append(item["min"])
                values.append(item["value"])
        np.savez(options["--dump"], coords=np.array(coords, np.int32).reshape(-1, 3), values=np.array(values, np.float32),
                 background=np.float32(grid.background))
    print(json.dumps({"convert_s": converted - start, "write_s": written - converted,
                      "active_voxels": grid.activeVoxelCount(), "leaves": grid.leafCount(),
                      "triangles": int(len(triangles))}))


if __name__ == "__main__":
    main(sys.argv[1:])
