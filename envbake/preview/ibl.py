"""preview.ibl: the IBL contact sheet. Spheres, one column per roughness 0..1, for a metal (F0 = 1)
and a dielectric (F0 = 0.04 over a diffuse albedo); per material a strip shaded by the split sum
(specular cube at lod = r (L - 1), trilinear, times F0 A + B from the LUT, plus albedo x irradiance),
a strip rendered by Monte Carlo integration of the rendering equation over the source HDRI with the
same BRDF (GGX or Beckmann, height-correlated Smith, Schlick Fresnel, plus albedo/pi), and a heat map
of their relative luminance difference.

The reference uses the multi-sample balance heuristic over the NDF (GGX visible normals or Beckmann
normals), the cosine lobe (dielectric) and the environment (pixels by luminance, dilated by one
pixel so bilinear reads stay below the pdf's bound), with per-pixel shifted Hammersley sets: a
bright sun converges without fireflies, and the picture is the same on every run.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import runtime
from ..constants import LUMINANCE, NDF_IDS
from ..errors import InputError
from ..options import NDFS
from . import compression
from .inputs import identify, is_float32, read_levels, rgba, source_path
from ..options import PREVIEW_DEFAULTS, PreviewOptions
from .page import label, tonemap

log = logging.getLogger("envbake")

GRAZING_NV = 0.3          # sphere pixels with n.v below this count as grazing in the figures
HEAT_MAX = 0.10           # relative error shown as the hottest colour of the heat map
METAL_F0, DIELECTRIC_F0 = 1.0, 0.04
CAMERA_DIST = 3.0         # sphere cells: camera distance from the unit sphere's centre
SPHERE_FILL = 0.9         # the sphere spans this fraction of its cell's smaller side
LUT_DISPLAY_SIZE = 128    # LUT baked in-process when no --lut is given

SPHERE_TAN_HALF = math.tan(math.asin(1.0 / CAMERA_DIST)) / SPHERE_FILL
"""tan(half field of view) of a sphere cell's camera, vertical and horizontal alike."""


@dataclass
class _IblInputs:
    """What the sheet renders from: the specular levels and irradiance cube (rgba), the LUT, the source."""
    specular: list
    irradiance: np.ndarray
    lut_table: np.ndarray
    lut_record: dict
    equirect: np.ndarray
    ndf: str
    rotate_degrees: float
    compression: dict | None = None   # block-compressed cubes: the uncompressed bake and the figures


def render(folder: Path, manifest: dict, options: PreviewOptions, progress):
    rt = runtime.get(options.device)
    ibl = _read_ibl(folder, manifest, options)
    w, h, columns = options.width, options.height, options.columns
    roughness = np.array([i / (columns - 1) for i in range(columns)], np.float32)
    # per material: split sum, reference, heat map (and the compression's heat map); rows left over stay dark
    labels = ["split sum", "reference", f"|error| 0-{100 * HEAT_MAX:g}%"]
    if ibl.compression:
        labels.append(f"compression |error| 0-{100 * HEAT_MAX:g}%")
    strip_h = h // (2 * len(labels))
    materials = (("metal", METAL_F0, 0.0), ("dielectric", DIELECTRIC_F0, options.albedo))
    runs = (3 if options.convergence else 2) + (1 if ibl.compression else 0)
    strips = _Strips(rt, ibl, roughness, options, progress, len(materials) * runs)
    layers, pairs, rows = {}, {}, []
    figures = {"ndf": ibl.ndf, "roughness": roughness.tolist(), "samples": options.samples,
               "lut": ibl.lut_record, "dominant_direction": options.dominant_direction,
               "grazing_nv": GRAZING_NV, "heat_max": HEAT_MAX}
    for name, f0, albedo in materials:
        material_layers, figures[name], pairs[name], material_rows = _material(strips, name, f0, albedo, strip_h,
                                                                               roughness, options)
        if ibl.compression:
            material_rows.append(_compression_strip(strips, ibl, name, material_layers, f0, albedo, strip_h,
                                                    options))
        layers.update(material_layers)
        rows += material_rows
    figures["sheet"] = {name: _sheet_errors([pairs[name]]) for name in pairs}
    figures["sheet"]["all"] = _sheet_errors(list(pairs.values()))
    figures["materials"] = {"metal": {"f0": METAL_F0, "albedo": 0.0},
                            "dielectric": {"f0": DIELECTRIC_F0, "albedo": options.albedo}}
    if ibl.compression:
        figures["compression"] = ibl.compression["figures"]
    image = np.zeros((h, w, 3), np.uint8)
    image[:len(rows) * strip_h] = np.concatenate(rows, axis=0)
    for i in range(len(rows)):
        label(image, 3, i * strip_h + 2, f"{materials[i // len(labels)][0]}: {labels[i % len(labels)]}")
    return image, figures, layers


def _compression_strip(strips: "_Strips", ibl: _IblInputs, name: str, material_layers: dict, f0: float,
                       albedo: float, height: int, options: PreviewOptions) -> np.ndarray:
    """The split sum from the uncompressed bake: its layer, each sphere's error of the compressed
    split sum against it (figures), and their heat map."""
    split = material_layers[f"{name}_split"]
    plain = strips.split_sum(height, f0, albedo, cubes=ibl.compression["cube_args"])
    material_layers[f"{name}_split_uncompressed"] = plain
    stats = sphere_errors(split, plain, options.columns)
    ibl.compression["figures"]["spheres"][name] = [
        {"roughness": float(i / (options.columns - 1)), "relative_error": e["relative_error"],
         "pixel_error": e["pixel_error"]} for i, e in enumerate(stats)]
    return _heat_strip(split, plain, options.exposure)


def _read_ibl(folder: Path, manifest: dict, options: PreviewOptions) -> _IblInputs:
    """The cubes the manifest names, the LUT and the source HDRI, checked against each other."""
    from ..hdri import read_hdri

    files, ndf, rotate_degrees, level_count = _ibl_record(folder / "manifest.json", manifest)
    specular = [rgba(level) for level in read_levels(files["specular"], "cube")]
    if len(specular) < level_count:
        raise InputError(files["specular"], f"holds {len(specular)} levels, manifest.json lists {level_count}")
    specular = specular[:level_count]  # an EXR cube holds OpenEXR's whole mip chain beyond the roughness levels
    irradiance = rgba(read_levels(files["irradiance"], "cube")[0])
    lut_table, lut_record = _load_lut(options, ndf)
    # warn=False: the bake that made this folder already said what it cleaned in the source
    env = read_hdri(source_path(folder, manifest["source"]), device=options.device, warn=False)
    if env.equirect is None:
        raise InputError(env.path, f"the reference renders from an equirect source, not a {env.layout}")
    if manifest["source"].get("sha256") not in (None, env.sha256):
        raise InputError(env.path, "changed since the IBL was baked (its sha256 differs from manifest.json)")
    ibl = _IblInputs(specular, irradiance, lut_table, lut_record, env.equirect, ndf, rotate_degrees)
    if compression.is_compressed(manifest):
        plain_specular, plain_irradiance = compression.rebake(env, manifest, ndf, rotate_degrees, options.device)
        ibl.compression = {"specular": plain_specular, "irradiance": plain_irradiance, "figures": {
            "format": manifest["specular"]["format"], "quality": manifest["specular"].get("quality"),
            "specular": compression.level_figures(specular, plain_specular),
            "irradiance": compression.level_figures([irradiance], [plain_irradiance]), "spheres": {}}}
    return ibl


class _Strips:
    """The sheet's kernel launches, one strip of spheres each, counted for the progress callback."""

    def __init__(self, rt, ibl: _IblInputs, roughness: np.ndarray, options: PreviewOptions, progress, total: int):
        self.rt, self.options, self.progress, self.total, self.done = rt, options, progress, total, 0
        self.cube_args = self.cubes(ibl.specular, ibl.irradiance, ibl.lut_table)
        if ibl.compression:
            ibl.compression["cube_args"] = self.cubes(ibl.compression["specular"], ibl.compression["irradiance"],
                                                      ibl.lut_table)
        self.rough_buf = rt.to_device(roughness)
        self.env_args = _environment_buffers(rt, ibl.equirect, ibl.rotate_degrees)
        self.ndf_id = np.int32(NDF_IDS[ibl.ndf])
        self.camera = sphere_camera(options.yaw)

    def cubes(self, specular: list, irradiance: np.ndarray, lut_table: np.ndarray) -> tuple:
        """preview_split_sum's arguments of the cubes and the LUT."""
        rt = self.rt
        offsets = np.cumsum([0] + [lv.shape[0] * lv.shape[1] * lv.shape[2] for lv in specular[:-1]]).astype(np.int32)
        return (rt.to_device(np.concatenate([rgba(lv).reshape(-1, 4) for lv in specular])),
                rt.to_device(offsets), np.int32(len(specular)), np.int32(specular[0].shape[1]),
                rt.to_device(rgba(irradiance)), np.int32(irradiance.shape[1]),
                rt.to_device(lut_table), np.int32(lut_table.shape[0]))

    def _run(self, kernel: str, height: int, *args) -> np.ndarray:
        w, rt = self.options.width, self.rt
        out = rt.empty(w * height * 16)
        rt.run(kernel, (w, height), np.int32(w), np.int32(height), np.int32(self.options.columns), self.rough_buf,
               *args, out)
        image = rt.to_host(out, (height, w, 4))
        self.done += 1
        if self.progress:
            self.progress(self.done, self.total)
        return image

    def split_sum(self, height: int, f0: float, albedo: float, cubes: tuple | None = None) -> np.ndarray:
        return self._run("preview_split_sum", height, *(cubes or self.cube_args), np.float32(f0), np.float32(albedo),
                         np.int32(self.options.dominant_direction), *self.camera)

    def reference(self, height: int, f0: float, albedo: float, samples: int) -> np.ndarray:
        n_spec, n_diff, n_env = _sample_split(samples, albedo > 0)
        return self._run("preview_reference", height, *self.env_args, self.ndf_id, np.float32(f0), np.float32(albedo),
                         np.int32(n_spec), np.int32(n_diff), np.int32(n_env), *self.camera)


def _material(strips: _Strips, name: str, f0: float, albedo: float, height: int, roughness, options: PreviewOptions):
    """One material's strips: (its layers, its per-sphere figures, (split, reference, 2x reference or
    None), its three picture rows: split sum, reference, heat map)."""
    split = strips.split_sum(height, f0, albedo)
    ref = strips.reference(height, f0, albedo, options.samples)
    layers = {f"{name}_split": split, f"{name}_reference": ref}
    stats = sphere_errors(split, ref, options.columns)
    if options.convergence:
        ref2 = strips.reference(height, f0, albedo, 2 * options.samples)
        layers[f"{name}_reference_2x"] = ref2
        for entry, change in zip(stats, sphere_errors(ref2, ref, options.columns)):
            entry["reference_change_2x"] = change["relative_error"]
            entry["reference_pixel_change_2x"] = change["pixel_error"]
    for r, entry in zip(roughness, stats):
        entry["roughness"] = float(r)
    log.info(f"preview: {name}: split sum vs reference, error of the mean luminance by roughness: " +
             " ".join(f"{e['roughness']:.2f}:{100 * e['relative_error']:.1f}%" for e in stats) +
             " (per pixel: " + " ".join(f"{100 * e['pixel_error']:.1f}%" for e in stats) + ")")
    rows = [tonemap(split[..., :3], options.exposure), tonemap(ref[..., :3], options.exposure),
            _heat_strip(split, ref, options.exposure)]
    return layers, stats, (split, ref, layers.get(f"{name}_reference_2x")), rows


def reference_spheres(equirect: np.ndarray, roughness, f0: float, albedo: float, cell: int,
                      samples: int = PREVIEW_DEFAULTS.samples, ndf: str = "ggx", rotate_degrees: float = 0.0,
                      yaw: float = 0.0, device: str | None = None) -> np.ndarray:
    """The preview's Monte Carlo reference for one material: a (cell, cell x len(roughness), 4) float32
    strip, one cell x cell view per roughness, of the unit sphere at the origin lit by `equirect`
    ((h, w, 3 or 4) linear, rotated by `rotate_degrees` about +Y as a bake would). Each cell's pinhole
    camera sits at CAMERA_DIST on +Z (turned by `yaw` degrees about +Y), looks at the origin with +Y up
    and spans 2 atan(SPHERE_TAN_HALF) both ways; pixel (row, column) of a cell is the ray through its
    centre, rows top first. rgb is outgoing radiance (the environment off the sphere), .w = n.v on the
    sphere and -1 elsewhere. For another renderer to draw the same scene."""
    rt = runtime.get(device)
    roughness = np.asarray(roughness, np.float32).reshape(-1)
    columns, width = len(roughness), cell * len(roughness)
    n_spec, n_diff, n_env = _sample_split(samples, albedo > 0)
    out = rt.empty(width * cell * 16)
    rt.run("preview_reference", (width, cell), np.int32(width), np.int32(cell), np.int32(columns),
           rt.to_device(roughness), *_environment_buffers(rt, rgba(np.asarray(equirect, np.float32)), rotate_degrees),
           np.int32(NDF_IDS[ndf]), np.float32(f0), np.float32(albedo),
           np.int32(n_spec), np.int32(n_diff), np.int32(n_env), *sphere_camera(yaw), out)
    return rt.to_host(out, (cell, width, 4))


def sphere_camera(yaw_degrees: float) -> tuple:
    """preview_split_sum / preview_reference arguments of the cells' camera."""
    yaw = math.radians(yaw_degrees)
    return (np.float32(SPHERE_TAN_HALF), np.float32(CAMERA_DIST), np.float32(math.cos(yaw)), np.float32(math.sin(yaw)))


def _environment_buffers(rt, equirect: np.ndarray, rotate_degrees: float) -> tuple:
    """preview_reference arguments of the source equirect: texels, size, sampling tables, rotation."""
    rot = math.radians(rotate_degrees)
    equirect = np.ascontiguousarray(equirect, np.float32)
    row_cdf, col_cdf, env_pdf = environment_distribution(equirect)
    return (rt.to_device(equirect), np.int32(equirect.shape[1]), np.int32(equirect.shape[0]),
            rt.to_device(row_cdf), rt.to_device(col_cdf), rt.to_device(env_pdf),
            np.float32(math.cos(rot)), np.float32(math.sin(rot)))


def environment_distribution(equirect: np.ndarray):
    """Environment sampling tables of an (h, w, 4) equirect: the row CDF (h + 1), the per-row column
    CDFs (h, w + 1) and the pdf table (h, w) = pixel probability x w h / (2 pi^2), so the solid-angle
    pdf at a direction is table / sin(theta). Weights: luminance dilated over the 3 x 3 bilinear
    footprint (wrapping in u), times sin(theta), plus a floor of 1e-3 of the mean."""
    h, w = equirect.shape[:2]
    lum = np.maximum(equirect[..., :3].astype(np.float64) @ LUMINANCE.astype(np.float64), 0.0)
    dilated = lum.copy()
    for dy in (-1, 0, 1):
        rows = np.clip(np.arange(h) + dy, 0, h - 1)
        for dx in (-1, 0, 1):
            dilated = np.maximum(dilated, np.roll(lum[rows], -dx, axis=1))
    sin_t = np.sin((np.arange(h) + 0.5) / h * np.pi)[:, None]
    weight = dilated + 1e-3 * max(float(dilated.mean()), 1e-30)
    weight = weight * sin_t
    row_sum = weight.sum(axis=1)
    total = row_sum.sum()
    row_cdf = np.concatenate([[0.0], np.cumsum(row_sum) / total])
    col_cdf = np.concatenate([np.zeros((h, 1)), np.cumsum(weight, axis=1) / row_sum[:, None]], axis=1)
    row_cdf[-1], col_cdf[:, -1] = 1.0, 1.0
    pdf = weight / total * (w * h) / (2.0 * np.pi * np.pi)
    return row_cdf.astype(np.float32), col_cdf.astype(np.float32), pdf.astype(np.float32)


def sphere_errors(test: np.ndarray, ref: np.ndarray, columns: int) -> list[dict]:
    """Per sphere (cell column) of two renders of one strip: relative_error = |mean Y_test - mean Y_ref|
    / mean Y_ref over the sphere's pixels (luminance Y), and pixel_error = sum |Y_test - Y_ref| /
    sum Y_ref (the heat map's measure) over all, grazing (n.v < GRAZING_NV) and interior pixels."""
    w = test.shape[1]
    col = np.minimum((np.arange(w) * columns) // w, columns - 1)
    y_test, y_ref = (test[..., :3] @ LUMINANCE).astype(np.float64), (ref[..., :3] @ LUMINANCE).astype(np.float64)
    nv = ref[..., 3]
    out = []
    for c in range(columns):
        sphere = (nv >= 0) & (col[None, :] == c)
        grazing = sphere & (nv < GRAZING_NV)
        ref_sum = float(y_ref[sphere].sum())
        entry = {"pixels": int(sphere.sum()),
                 "relative_error": abs(float(y_test[sphere].sum()) - ref_sum) / ref_sum if ref_sum > 0 else 0.0}
        for key, mask in (("pixel_error", sphere), ("grazing_pixel_error", grazing),
                          ("interior_pixel_error", sphere & ~grazing)):
            total = float(y_ref[mask].sum())
            entry[key] = float(np.abs(y_test[mask] - y_ref[mask]).sum() / total) if total > 0 else 0.0
        entry["mean_luminance"] = float(y_ref[sphere].mean()) if sphere.any() else 0.0
        out.append(entry)
    return out


def _sheet_errors(pairs) -> dict:
    """Over every sphere pixel of (split, reference, reference at 2x or None) strips: the split sum's
    sum |dY| / sum Y against the reference, and the reference's against its 2x-sample render."""
    def l1(a, b):
        ya, yb = (a[..., :3] @ LUMINANCE).astype(np.float64), (b[..., :3] @ LUMINANCE).astype(np.float64)
        mask = b[..., 3] >= 0
        return float(np.abs(ya - yb)[mask].sum()), float(yb[mask].sum())
    err = [l1(split, ref) for split, ref, _ in pairs]
    out = {"split_sum_pixel_error": sum(e[0] for e in err) / max(sum(e[1] for e in err), 1e-30)}
    if all(ref2 is not None for _, _, ref2 in pairs):
        change = [l1(ref, ref2) for _, ref, ref2 in pairs]
        out["reference_pixel_change_2x"] = sum(c[0] for c in change) / max(sum(c[1] for c in change), 1e-30)
    return out


def _sample_split(samples: int, diffuse: bool) -> tuple[int, int, int]:
    """(NDF, cosine, environment) sample counts."""
    if diffuse:  # the cosine lobe carries the sky; the environment strategy the sun
        q = max(1, samples // 4)
        return q, samples - 2 * q, q
    half = samples // 2
    return half, 0, samples - half


def _heat_strip(split: np.ndarray, ref: np.ndarray, exposure: float) -> np.ndarray:
    """Relative luminance error on the spheres as a heat map; the skybox behind, dimmed."""
    y_split, y_ref = split[..., :3] @ LUMINANCE, ref[..., :3] @ LUMINANCE
    err = np.abs(y_split - y_ref) / np.maximum(y_ref, 1e-8)
    out = (tonemap(ref[..., :3], exposure).astype(np.float32) * 0.25).astype(np.uint8)
    sphere = ref[..., 3] >= 0
    out[sphere] = heat_colour(err[sphere] / HEAT_MAX)
    return out


def heat_colour(x: np.ndarray) -> np.ndarray:
    """uint8 RGB of x in [0, 1] (clamped): black, blue, magenta, orange, yellow-white."""
    stops = np.array([[0, 0, 0], [30, 40, 200], [200, 40, 160], [250, 140, 30], [255, 250, 200]], np.float32)
    t = np.clip(np.asarray(x, np.float32), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(t.astype(np.int32), len(stops) - 2)
    f = (t - i)[..., None]
    return np.round(stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def _load_lut(options: PreviewOptions, ndf: str):
    """The (N, N, 2) split-sum LUT for `ndf` (height-correlated Smith, A and B), and its record."""
    from .. import lut as lut_stage

    if options.lut is None:
        table = lut_stage.bake(lut_stage.LutOptions(size=LUT_DISPLAY_SIZE, ndf=ndf, device=options.device))
        return np.ascontiguousarray(table, np.float32), {"file": None, "size": LUT_DISPLAY_SIZE, "baked": True}
    path = Path(options.lut)
    kind, record = identify(path)
    if kind != "lut":
        raise InputError(path, "--lut must be a BRDF LUT written by envbake lut")
    if record.get("ndf") != ndf:
        raise InputError(path, f"is a {record.get('ndf')} LUT but the IBL was prefiltered with {ndf}")
    if record.get("multiscatter") or "correlated" not in str(record.get("geometry", "")):
        raise InputError(path, "the preview needs the single-scatter, height-correlated Smith LUT (A, B)")
    table = read_levels(path, "2d")[0]
    if table.ndim != 3 or table.shape[0] != table.shape[1] or table.shape[2] < 2:
        raise InputError(path, f"a LUT must be square with two channels, not {table.shape}")
    return np.ascontiguousarray(table[..., :2], np.float32), {"file": str(path), "size": int(table.shape[0])}


def _ibl_record(manifest_path: Path, manifest: dict):
    """What the IBL sheet reads from manifest.json, checked (a damaged manifest fails here, naming
    itself): the specular and irradiance cubes (files in the folder), the NDF, the rotation in
    degrees and the number of roughness levels; and that the source HDRI's record has a path (and
    perhaps a sha256)."""
    def bad(problem):
        return InputError(manifest_path, problem)

    if "irradiance" not in manifest:
        raise bad("has no irradiance cube (bake without --no-irradiance)")
    files = {}
    for name in ("specular", "irradiance"):
        entry = manifest[name]
        file = entry.get("file") if isinstance(entry, dict) else None
        if not (isinstance(file, str) and file not in ("", ".", "..") and Path(file).name == file):
            raise bad(f"{name}.file must name a file in its folder, not {file!r}")
        files[name] = manifest_path.parent / file
        if not os.path.isfile(files[name]):  # False, not OSError, for a name too long for the file system
            raise InputError(files[name], f"no such file (the {name} cube of {manifest_path.parent})")
    ndf = manifest["specular"].get("ndf", "ggx")
    if not (isinstance(ndf, str) and ndf in NDFS):
        raise bad(f"specular.ndf must be one of {', '.join(NDFS)}, not {ndf!r}")
    levels = manifest["specular"].get("levels")
    if not (isinstance(levels, list) and levels):
        raise bad("specular.levels must list the roughness levels")
    source = manifest.get("source")
    if not (isinstance(source, dict) and isinstance(source.get("path"), str) and source["path"]
            and isinstance(source.get("sha256"), (str, type(None)))):
        raise bad("source must hold the HDRI's path (and its sha256)")
    rotate = manifest.get("rotate_degrees", 0.0)
    if not is_float32(rotate):
        raise bad(f"rotate_degrees must be a finite number, not {rotate!r}")
    return files, ndf, float(rotate), len(levels)
