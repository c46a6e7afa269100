"""What the real OpenVDB reads in a .vdb file: run by the system python (/usr/bin/python3) with
Debian's python3-openvdb (module pyopenvdb), never with envbake's environment.

    /usr/bin/python3 tests/openvdb_probe.py request.json result.npz

The request (JSON): file, grid (its name), dense ([nx, ny, nz]: copy the values of index box
0 .. n - 1 out), active (list every active voxel), points ([[i, j, k], ...]: value, active flag and
tree depth of each). The result: an .npz of those arrays and "info", a JSON string of the grid's
class, background, name, voxel size, counts, metadata and index-to-world of each point.
"""

import json
import sys

import numpy as np
import pyopenvdb as vdb


def main(request_path, result_path):
    request = json.load(open(request_path))
    grid = vdb.read(request["file"], request["grid"])
    metadata = {k: (list(v) if isinstance(v, tuple) else v) for k, v in grid.metadata.items()}
    info = {"class": str(grid.gridClass), "background": grid.background, "name": grid.name,
            "value_type": grid.valueTypeName, "voxel_size": list(grid.transform.voxelSize()),
            "active_voxels": grid.activeVoxelCount(), "leaf_count": grid.leafCount(),
            "half": bool(grid.saveFloatAsHalf), "metadata": metadata,
            "file_metadata": {k: str(v) for k, v in vdb.readMetadata(request["file"]).items()},
            "min_max": list(grid.evalMinMax()), "library": list(vdb.LIBRARY_VERSION)}
    out = {}
    if request.get("dense"):
        nx, ny, nz = request["dense"]
        dense = np.zeros((nx, ny, nz), np.float32)
        grid.copyToArray(dense, ijk=(0, 0, 0))
        out["dense"] = dense
    if request.get("active"):
        coords, values, tiles = [], [], 0
        for item in grid.citerOnValues():
            if item["count"] != 1:
                tiles += 1
                continue
            coords.append(item["min"])
            values.append(item["value"])
        out["active_coords"] = np.array(coords, np.int64).reshape(-1, 3)
        out["active_values"] = np.array(values, np.float32)
        info["active_tiles"] = tiles
    points = request.get("points") or []
    if points:
        accessor = grid.getConstAccessor()
        out["point_values"] = np.array([accessor.getValue(tuple(p)) for p in points], np.float32)
        out["point_active"] = np.array([accessor.isValueOn(tuple(p)) for p in points], bool)
        out["point_depth"] = np.array([accessor.getValueDepth(tuple(p)) for p in points], np.int64)
        info["world"] = [list(grid.transform.indexToWorld(tuple(p))) for p in points]
    np.savez(result_path, info=np.array(json.dumps(info)), **out)


if __name__ == "__main__":
    main(*sys.argv[1:3])
