"""preview: pictures that prove a bake — split-sum spheres beside a Monte Carlo reference, distance-field
soft shadows for several k, and the BRDF LUT's two channels.

    import envbake.preview as pv
    result = pv.preview("sky_ibl", "sky_preview.png", pv.PreviewOptions(width=1024, height=512))
    result.figures["metal"][3]["relative_error"]     # split sum vs reference, roughness 0.375
    pv.preview("torus_sdf.ktx2", "shadows.html")     # one self-contained page (PNG + numbers)

What `path` is decides the picture:
  an IBL folder (manifest.json from `envbake prefilter`): a contact sheet of spheres, one column per
    roughness 0..1, for a metal (F0 = 1) and a dielectric (F0 = 0.04 over a diffuse albedo); per
    material a row shaded by the split sum (specular cube at lod = r (L - 1), trilinear, times
    F0 A + B from the LUT, plus albedo x irradiance), a row rendered by Monte Carlo integration of
    the rendering equation over the source HDRI with the same BRDF (GGX or Beckmann, height-correlated
    Smith, Schlick Fresnel, plus albedo/pi), and a heat map of their relative luminance difference;
  a distance volume (`envbake sdf`, with its .json sidecar): the object sphere-traced from the volume
    on a ground plane, one panel per soft-shadow k (min(k SDF(p) / |p - o|, 1) over the shadow ray's
    steps) and one hard-shadow panel;
  a BRDF LUT (`envbake lut`, with its sidecar): both channels as images with labelled axes.
A `.png` output gets its numbers in `<name>.json` beside it; an `.html` output is one page holding
the PNG (a base64 data URI) and the numbers.

The reference uses the multi-sample balance heuristic over the NDF (GGX visible normals or Beckmann
normals), the cosine lobe (dielectric) and the environment (pixels by luminance, dilated by one
pixel so bilinear reads stay below the pdf's bound), with per-pixel shifted Hammersley sets: a
6.5e3 sun converges without fireflies, and the picture is the same on every run.
"""

from __future__ import annotations

import base64
import contextlib
import html
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__, containers, raw, runtime
from .errors import InputError, OptionError
from .fileio import atomic_path, refuse_inputs, write_bytes, write_json
from .imageio import png_bytes, write_png
from .options import NDFS

log = logging.getLogger("envbake")
Progress = Callable[[int, int], None]  # (done, total) in rendered strips or panels

LUMINANCE = np.array([0.2126, 0.7152, 0.0722], np.float32)
GRAZING_NV = 0.3          # sphere pixels with n.v below this count as grazing in the figures
HEAT_MAX = 0.10           # relative error shown as the hottest colour of the heat map
METAL_F0, DIELECTRIC_F0 = 1.0, 0.04
CAMERA_DIST = 3.0         # sphere cells: camera distance from the unit sphere's centre
SPHERE_FILL = 0.9         # the sphere spans this fraction of its cell's smaller side
PENUMBRA = (0.05, 0.95)   # visibility strictly between these counts as partial shadow
LUT_DISPLAY_SIZE = 128    # LUT baked in-process when no --lut is given
FLOAT32_MAX = 3.4028234663852886e38  # the largest sidecar number a kernel argument holds


@dataclass(frozen=True)
class PreviewOptions:
    width: int = 1024
    """Width of the picture in pixels (the contact sheet, the shadow panels together, the LUT sheet)."""
    height: int = 512
    """Height of the picture in pixels."""
    columns: int = 9
    """IBL: spheres per row, roughness (i / (columns - 1)) for i = 0..columns-1 (at least 6)."""
    samples: int = 256
    """IBL: Monte Carlo samples per reference pixel (half NDF, half environment for the metal; a
    quarter NDF, half cosine, a quarter environment for the dielectric)."""
    convergence: bool = False
    """IBL: also render the reference with twice the samples and report how much it changes."""
    exposure: float = 0.0
    """Exposure in EV before the tone map (x 2^EV)."""
    albedo: float = 0.5
    """IBL: diffuse albedo of the dielectric (grey)."""
    yaw: float = 0.0
    """IBL: turn the sphere camera about +Y by this many degrees (0: looking toward -Z)."""
    dominant_direction: bool = True
    """IBL: look the prefiltered cube up along the lobe's dominant direction, mix(n, R, s (sqrt(s) + a))
    with s = 1 - a, a = r^2 (Lagarde & de Rousiers 2014), instead of the mirror direction R."""
    lut: str | None = None
    """IBL: a BRDF LUT file (envbake lut); default: bake one in memory for the IBL's NDF."""
    k: tuple[float, ...] = (2.0, 8.0, 32.0)
    """SDF: soft-shadow sharpness k of each panel (a hard-shadow panel is always added)."""
    light: tuple[float, float, float] = (-0.5, 0.8, 0.35)
    """SDF: direction toward the light (world, +Y up; normalised)."""
    device: str | None = None
    """OpenCL device (see envbake.runtime)."""


PREVIEW_DEFAULTS = PreviewOptions()


@dataclass
class PreviewResult:
    kind: str
    """ibl, sdf or lut."""
    path: Path
    """The picture written (.png or .html)."""
    image: np.ndarray
    """The picture as uint8 (height, width, 3)."""
    figures: dict
    """The numbers written beside the picture (see the JSON)."""
    layers: dict = field(default_factory=dict)
    """Linear float32 renders by name (IBL: metal_split, metal_reference, ...; SDF: k2, hard, ...),
    channels last, .w = n.v on spheres / visibility on the ground / -1 elsewhere."""


def preview(path, output=None, options: PreviewOptions = PREVIEW_DEFAULTS,
            progress: Progress | None = None) -> PreviewResult:
    """Render the preview of `path` (an IBL folder, an SDF volume or a BRDF LUT) to `output`
    (.png with a .json of the numbers beside it, or .html); default output by kind: preview.png,
    shadows.png, lut.png."""
    check_options(options)
    path = Path(path)
    kind, record = identify(path)
    if output is not None and Path(output).suffix.lower() not in (".png", ".html"):
        raise OptionError(f"{output}: the output must be a .png or .html file")
    output = Path(output) if output is not None else Path({"ibl": "preview.png", "sdf": "shadows.png",
                                                           "lut": "lut.png"}[kind])
    refuse_inputs([output, output.with_suffix(".json")], _inputs(path, kind, record, options))
    render = {"ibl": _preview_ibl, "sdf": _preview_sdf, "lut": _preview_lut}[kind]
    image, figures, layers = render(path, record, options, progress)
    figures = {"envbake_version": __version__, "kind": kind, "input": str(path), **figures}
    _write(output, image, figures)
    return PreviewResult(kind, output, image, figures, layers)


def identify(path: Path) -> tuple[str, dict]:
    """(kind, manifest) of an IBL folder (manifest.json) or a file with an envbake .json sidecar."""
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_dir():
        manifest_path = path / "manifest.json"
        if not manifest_path.is_file():
            raise InputError(path, "is a folder without manifest.json (not an envbake prefilter output)")
        record = _read_json(manifest_path)
        if record.get("kind") != "ibl" or "specular" not in record:
            raise InputError(manifest_path, "is not an IBL manifest (kind 'ibl' with a specular entry)")
        return "ibl", record
    sidecar = containers.sidecar_path(path)
    if not sidecar.is_file():
        raise InputError(path, f"has no sidecar {sidecar.name} (preview reads envbake sdf and lut outputs)")
    record = _read_json(sidecar)
    kind = record.get("kind")
    kind = {"sdf": "sdf", "brdf_lut": "lut"}.get(kind) if isinstance(kind, str) else None  # a list: no kind
    if kind is None:
        raise InputError(sidecar, f"kind '{record.get('kind')}' is neither 'sdf' nor 'brdf_lut'")
    return kind, record


def _inputs(path: Path, kind: str, record: dict, options: PreviewOptions) -> list[Path]:
    """Every file the preview reads: the folder's files or the file and its sidecar, the LUT, the HDRI."""
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path, containers.sidecar_path(path)]
    if options.lut:
        files += [Path(options.lut), containers.sidecar_path(options.lut)]
    if kind == "ibl" and isinstance(record.get("source"), dict) and isinstance(record["source"].get("path"), str):
        with contextlib.suppress(InputError, ValueError):  # a missing or odd source is reported where it is read
            files.append(_source_path(path, record["source"]))
    return files


def check_options(options: PreviewOptions) -> None:
    if not (16 <= options.width <= 8192 and 16 <= options.height <= 8192):
        raise OptionError(f"the picture size must be 16..8192 pixels a side, not {options.width} x {options.height}")
    if not 6 <= options.columns <= 64:
        raise OptionError(f"--columns must be between 6 and 64, not {options.columns}")
    if not 4 <= options.samples <= 1 << 16:
        raise OptionError(f"--samples must be between 4 and 65536, not {options.samples}")
    if not 0.0 <= options.albedo <= 1.0:
        raise OptionError(f"--albedo must be between 0 and 1, not {options.albedo}")
    if not options.k or any(not (k > 0 and math.isfinite(k)) for k in options.k):
        raise OptionError(f"--k must be positive numbers, not {','.join(map(str, options.k))}")
    if len(options.light) != 3 or not all(map(math.isfinite, options.light)) or options.light[1] <= 0:
        raise OptionError(f"--light must be x,y,z with y > 0 (a light above the ground), not "
                          f"{','.join(map(str, options.light))}")
    if not math.isfinite(options.exposure):
        raise OptionError("--exposure must be a finite number")


# ---------------------------------------------------------------------------------------------
# IBL contact sheet


def _preview_ibl(folder: Path, manifest: dict, options: PreviewOptions, progress):
    from .hdri import read_hdri

    rt = runtime.get(options.device)
    files, ndf, rotate_degrees, level_count = _ibl_record(folder / "manifest.json", manifest)
    specular = [_rgba(level) for level in _read_levels(files["specular"], "cube")]
    if len(specular) < level_count:
        raise InputError(files["specular"], f"holds {len(specular)} levels, manifest.json lists {level_count}")
    specular = specular[:level_count]  # an EXR cube holds OpenEXR's whole mip chain beyond the roughness levels
    irradiance = _rgba(_read_levels(files["irradiance"], "cube")[0])
    lut_table, lut_record = _load_lut(options, ndf)
    # warn=False: the bake that made this folder already said what it cleaned in the source
    env = read_hdri(_source_path(folder, manifest["source"]), device=options.device, warn=False)
    if env.equirect is None:
        raise InputError(env.path, f"the reference renders from an equirect source, not a {env.layout}")
    if manifest["source"].get("sha256") not in (None, env.sha256):
        raise InputError(env.path, "changed since the IBL was baked (its sha256 differs from manifest.json)")

    w, h, columns = options.width, options.height, options.columns
    roughness = np.array([i / (columns - 1) for i in range(columns)], np.float32)
    strip_h = h // 6  # six strips: split sum, reference, heat map per material (rows left over stay dark)
    n0 = specular[0].shape[1]
    offsets = np.cumsum([0] + [lv.shape[0] * lv.shape[1] * lv.shape[2] for lv in specular[:-1]]).astype(np.int32)
    spec_buf = rt.to_device(np.concatenate([lv.reshape(-1, 4) for lv in specular]))
    irr_buf, lut_buf = rt.to_device(irradiance), rt.to_device(lut_table)
    rough_buf, offset_buf = rt.to_device(roughness), rt.to_device(offsets)
    env_bufs = _environment_buffers(rt, env.equirect, rotate_degrees)
    camera = _sphere_camera(options.yaw)
    ndf_id = np.int32(("ggx", "beckmann").index(ndf))
    materials = (("metal", METAL_F0, 0.0), ("dielectric", DIELECTRIC_F0, options.albedo))
    total = len(materials) * (3 if options.convergence else 2)
    done = 0

    def strip(kernel, height, *args):
        nonlocal done
        out = rt.empty(w * height * 16)
        rt.run(kernel, (w, height), np.int32(w), np.int32(height), np.int32(columns), rough_buf, *args, out)
        image = rt.to_host(out, (height, w, 4))
        done += 1
        if progress:
            progress(done, total)
        return image

    def reference(height, f0, albedo, samples):
        n_spec, n_diff, n_env = _sample_split(samples, albedo > 0)
        return strip("preview_reference", height, *env_bufs, ndf_id, np.float32(f0), np.float32(albedo),
                     np.int32(n_spec), np.int32(n_diff), np.int32(n_env), *camera)

    pairs = {}
    layers, figures, rows = {}, {"ndf": ndf, "roughness": roughness.tolist(), "samples": options.samples,
                                 "lut": lut_record, "dominant_direction": options.dominant_direction, "grazing_nv": GRAZING_NV, "heat_max": HEAT_MAX}, []
    for m, (name, f0, albedo) in enumerate(materials):
        height = strip_h
        split = strip("preview_split_sum", height, spec_buf, offset_buf, np.int32(len(specular)), np.int32(n0),
                      irr_buf, np.int32(irradiance.shape[1]), lut_buf, np.int32(lut_table.shape[0]),
                      np.float32(f0), np.float32(albedo), np.int32(options.dominant_direction), *camera)
        ref = reference(height, f0, albedo, options.samples)
        layers[f"{name}_split"], layers[f"{name}_reference"] = split, ref
        stats = sphere_errors(split, ref, columns)
        if options.convergence:
            ref2 = reference(height, f0, albedo, 2 * options.samples)
            layers[f"{name}_reference_2x"] = ref2
            for entry, change in zip(stats, sphere_errors(ref2, ref, columns)):
                entry["reference_change_2x"] = change["relative_error"]
                entry["reference_pixel_change_2x"] = change["pixel_error"]
        pairs[name] = (split, ref, layers.get(f"{name}_reference_2x"))
        for r, entry in zip(roughness, stats):
            entry["roughness"] = float(r)
        figures[name] = stats
        log.info(f"preview: {name}: split sum vs reference, error of the mean luminance by roughness: " +
                 " ".join(f"{e['roughness']:.2f}:{100 * e['relative_error']:.1f}%" for e in stats) +
                 " (per pixel: " + " ".join(f"{100 * e['pixel_error']:.1f}%" for e in stats) + ")")
        rows += [tonemap(split[..., :3], options.exposure), tonemap(ref[..., :3], options.exposure),
                 _heat_strip(split, ref, options.exposure)]
    figures["sheet"] = {name: _sheet_errors([pairs[name]]) for name in pairs}
    figures["sheet"]["all"] = _sheet_errors(list(pairs.values()))
    figures["materials"] = {"metal": {"f0": METAL_F0, "albedo": 0.0},
                            "dielectric": {"f0": DIELECTRIC_F0, "albedo": options.albedo}}
    image = np.zeros((h, w, 3), np.uint8)
    image[:6 * strip_h] = np.concatenate(rows, axis=0)
    labels = ["split sum", "reference", f"|error| 0-{100 * HEAT_MAX:g}%"]
    for i in range(6):
        _label(image, 3, i * strip_h + 2, f"{materials[i // 3][0]}: {labels[i % 3]}")
    return image, figures, layers


SPHERE_TAN_HALF = math.tan(math.asin(1.0 / CAMERA_DIST)) / SPHERE_FILL
"""tan(half field of view) of a sphere cell's camera, vertical and horizontal alike."""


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
           rt.to_device(roughness), *_environment_buffers(rt, _rgba(np.asarray(equirect, np.float32)), rotate_degrees),
           np.int32(("ggx", "beckmann").index(ndf)), np.float32(f0), np.float32(albedo),
           np.int32(n_spec), np.int32(n_diff), np.int32(n_env), *_sphere_camera(yaw), out)
    return rt.to_host(out, (cell, width, 4))


def _sphere_camera(yaw_degrees: float) -> tuple:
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
    from . import lut as lut_stage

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
    table = _read_levels(path, "2d")[0]
    if table.ndim != 3 or table.shape[0] != table.shape[1] or table.shape[2] < 2:
        raise InputError(path, f"a LUT must be square with two channels, not {table.shape}")
    return np.ascontiguousarray(table[..., :2], np.float32), {"file": str(path), "size": int(table.shape[0])}


def _source_path(folder: Path, source: dict) -> Path:
    """The HDRI the IBL was baked from: as recorded, else relative to the IBL folder."""
    recorded = Path(source["path"])
    for candidate in (recorded, folder / recorded, folder / recorded.name):
        if candidate.is_file():
            return candidate
    raise InputError(folder / "manifest.json", f"names the source HDRI {str(recorded)!r}, which is missing "
                     "(the reference renders from it)")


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
        if not files[name].is_file():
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
    if not _is_float32(rotate):
        raise bad(f"rotate_degrees must be a finite number, not {rotate!r}")
    return files, ndf, float(rotate), len(levels)


def _is_float32(value) -> bool:
    """Whether a JSON value is a number (not a bool) that a float32 holds finitely, as the kernels take it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return abs(float(value)) <= FLOAT32_MAX
    except OverflowError:  # an int beyond float range
        return False


# ---------------------------------------------------------------------------------------------
# SDF shadows


def _preview_sdf(path: Path, record: dict, options: PreviewOptions, progress):
    rt = runtime.get(options.device)
    volume = _read_sdf_volume(path, record)
    nz, ny, nx = volume.shape
    h = float(record["voxel_size"])
    lo = np.asarray(record["origin"], np.float64)
    hi = lo + np.array([nx, ny, nz]) * h
    ground, centre, radius = object_placement(volume, lo, h)
    light = np.asarray(options.light, np.float64)
    light /= np.linalg.norm(light)

    panels = [(f"k{k:g}", float(k)) for k in options.k] + [("hard", 0.0)]
    grid_cols = 2 if len(panels) > 1 else 1
    grid_rows = -(-len(panels) // grid_cols)
    pw, ph = options.width // grid_cols, options.height // grid_rows
    eye, axes, tan_half = _sdf_camera(centre, radius, ground, pw / ph)
    vol_buf = rt.to_device(np.ascontiguousarray(volume, np.float32))
    f4 = lambda v: np.array([*v, 0.0], np.float32)  # noqa: E731
    layers, figures = {}, {"light": light.tolist(), "ground_y": ground, "k": list(options.k),
                           "penumbra_range": list(PENUMBRA), "panels": {}}
    for done, (name, k) in enumerate(panels, 1):
        out = rt.empty(pw * ph * 16)
        rt.run("preview_sdf", (pw, ph), np.int32(pw), np.int32(ph), vol_buf, np.int32(nx), np.int32(ny),
               np.int32(nz), f4(lo), f4(hi), np.float32(h), np.float32(ground), f4(light), np.float32(k),
               f4(eye), f4(axes[0]), f4(axes[1]), f4(axes[2]), np.float32(tan_half), out)
        layers[name] = rt.to_host(out, (ph, pw, 4))
        if progress:
            progress(done, len(panels))
    hard = layers["hard"][..., 3]
    ground_px = hard >= 0
    for name, k in panels:
        vis = layers[name][..., 3][ground_px]
        entry = {"k": k if k > 0 else None,
                 "penumbra_fraction": float(np.mean((vis > PENUMBRA[0]) & (vis < PENUMBRA[1]))),
                 "shadow_fraction": float(np.mean(vis <= PENUMBRA[0])),
                 "differs_from_hard": float(np.mean(np.abs(vis - hard[ground_px]) > PENUMBRA[0]))}
        figures["panels"][name] = entry
    figures["ground_pixels"] = int(ground_px.sum())
    log.info("preview: partial-shadow fraction of the ground: " +
             " ".join(f"{n}:{100 * e['penumbra_fraction']:.1f}%" for n, e in figures["panels"].items()))
    image = np.zeros((grid_rows * ph, grid_cols * pw, 3), np.uint8)
    for i, (name, k) in enumerate(panels):
        r, c = divmod(i, grid_cols)
        image[r * ph:(r + 1) * ph, c * pw:(c + 1) * pw] = _srgb8(np.clip(layers[name][..., :3] * 2 ** options.exposure, 0, 1))
        _label(image, c * pw + 4, r * ph + 3, f"soft shadow k = {k:g}" if k > 0 else "hard shadow")
    return image, figures, layers


def object_placement(volume: np.ndarray, origin: np.ndarray, h: float):
    """(ground_y, centre, radius): the plane under the object's lowest surface point (the first
    zero crossing of each vertical column, interpolated) and the object's bounding sphere."""
    inside = volume <= 0
    if not inside.any():
        inside = np.abs(volume) <= h  # an unsigned field: the shell around the surface
    if not inside.any():
        raise InputError("volume", "has no surface (no value at or below zero)")
    nz, ny, nx = volume.shape
    zs, ys, xs = np.nonzero(inside)
    centres = origin + (np.stack([xs, ys, zs], axis=1) + 0.5) * h
    lo, hi = centres.min(axis=0) - 0.5 * h, centres.max(axis=0) + 0.5 * h
    first = np.argmax(inside, axis=1)               # (nz, nx): first inside row of each column
    has = inside.any(axis=1)
    j = first[has]
    zi, xi = np.nonzero(has)
    above = np.maximum(j - 1, 0)
    v0, v1 = volume[zi, above, xi].astype(np.float64), volume[zi, j, xi].astype(np.float64)
    frac = np.where((j > 0) & (v0 > v1), v0 / np.maximum(v0 - v1, 1e-30), 0.5)
    ground = float(np.min(origin[1] + (above + 0.5 + frac * (j > 0)) * h))
    return ground, 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))


def _sdf_camera(centre, radius, ground, aspect):
    """A camera 25 degrees above the ground, 35 degrees round from +Z, framing the object and its shadow."""
    target = np.array([centre[0], ground + 0.8 * (centre[1] - ground), centre[2]])
    el, az = math.radians(25.0), math.radians(35.0)
    back = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    tan_half = 0.5
    eye = target + back * (2.2 * radius / tan_half)
    fwd = -back
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return eye, (right, up, fwd), tan_half


def _read_sdf_volume(path: Path, record: dict) -> np.ndarray:
    """The (nz, ny, nx) float32 distances of an envbake sdf output (KTX2, DDS or raw), decoded, after
    checking what the sidecar says of them (a damaged sidecar fails here, naming itself)."""
    sidecar = containers.sidecar_path(path)
    dims, h, origin = record.get("dims"), record.get("voxel_size"), record.get("origin")
    if not (isinstance(dims, list) and len(dims) == 3 and
            all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in dims)):
        raise InputError(sidecar, f"dims must be three voxel counts, not {dims!r}")
    if not (_is_float32(h) and h > 0):
        raise InputError(sidecar, f"voxel_size must be a positive number, not {h!r}")
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(_is_float32, origin))):
        raise InputError(sidecar, f"origin must be three numbers, not {origin!r}")
    encoding = record.get("encoding", {})
    if not (isinstance(encoding, dict) and all(_is_float32(encoding.get(k, 0.0)) for k in ("scale", "bias"))):
        raise InputError(sidecar, "encoding must be a table with numbers for scale and bias")
    nx, ny, nz = dims
    if record.get("container") == "raw":
        fmt = record.get("format")
        if fmt not in raw.FORMATS:
            raise InputError(sidecar, f"unknown raw format {fmt!r}")
        volume = raw.read(path, fmt, dims).levels[0][..., 0]
    else:
        level = _read_levels(path, "3d")[0]
        if level.shape[:3] != (nz, ny, nx):
            raise InputError(path, f"is {level.shape[:3]} voxels (z, y, x), the sidecar says {(nz, ny, nx)}")
        volume = np.asarray(level[..., 0], np.float32)
    if encoding.get("type") == "unorm8":
        log.warning(f"preview: {path}: an r8 volume holds distances only within its narrow band; "
                    "soft shadows from farther away come out darker than with r16f")
    volume = volume * np.float32(encoding.get("scale", 1.0)) + np.float32(encoding.get("bias", 0.0))
    if not np.isfinite(volume).all():
        raise InputError(path, "holds NaN or infinite distances (after the sidecar's scale and bias)")
    if not (volume <= h).any():
        raise InputError(path, "has no surface (no distance at or below one voxel)")
    return volume


# ---------------------------------------------------------------------------------------------
# LUT


def _preview_lut(path: Path, record: dict, options: PreviewOptions, progress):
    table = _read_levels(path, "2d")[0]
    if table.ndim != 3 or table.shape[2] < 2:
        raise InputError(path, f"a LUT has two channels, not shape {table.shape}")
    w, hgt = options.width, options.height
    margin_l, margin_t, margin_b = 56, 24, 36
    size = min(hgt - margin_t - margin_b, w // 2 - margin_l - 8)
    if size < 8:  # two labelled panels of at least 8 x 8
        raise OptionError(f"--size {w}x{hgt} is too small for a LUT preview (at least "
                          f"{2 * (margin_l + 16)}x{margin_t + margin_b + 8})")
    image = np.full((hgt, w, 3), 24, np.uint8)
    channels = record.get("channels") or ["R", "G"]
    if not (isinstance(channels, list) and len(channels) >= 2 and all(isinstance(c, str) for c in channels)):
        raise InputError(containers.sidecar_path(path), f"channels must be a list of two names, not {channels!r}")
    figures = {"size": int(table.shape[0]), "ndf": record.get("ndf"), "geometry": record.get("geometry"),
               "axes": record.get("axes"), "channels": {}}
    for c in range(2):
        rows = ((np.arange(size) + 0.5) * table.shape[0] / size).astype(int)
        cols = ((np.arange(size) + 0.5) * table.shape[1] / size).astype(int)
        values = np.clip(table[rows][:, cols, c], 0.0, 1.0)
        x0 = c * (w // 2) + margin_l
        image[margin_t:margin_t + size, x0:x0 + size] = np.round(values * 255).astype(np.uint8)[..., None]
        _label(image, x0, 4, channels[c].split(";")[0])
        _label(image, x0, margin_t + size + 4, "n.v: 0")
        _label(image, x0 + size - 30, margin_t + size + 4, "1")
        _label(image, x0 + size // 2 - 20, margin_t + size + 18, "n.v ->")
        _label(image, x0 - 52, margin_t, "r: 0")
        _label(image, x0 - 52, margin_t + size - 14, "r: 1")
        _label(image, x0 - 52, margin_t + size // 2 - 7, "rough")
        ch = table[..., c]
        figures["channels"]["RG"[c]] = {"meaning": channels[c], "min": float(ch.min()), "max": float(ch.max()),
                                        "mean": float(ch.mean(dtype=np.float64))}
    if progress:
        progress(1, 1)
    return image, figures, {"table": np.ascontiguousarray(table[..., :2], np.float32)}


# ---------------------------------------------------------------------------------------------
# images and files


def tonemap(rgb: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear radiance -> uint8 sRGB through Narkowicz's ACES filmic fit, after x 2^exposure."""
    x = np.maximum(rgb.astype(np.float32), 0.0) * np.float32(2.0 ** exposure)
    mapped = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    return _srgb8(mapped)


def _srgb8(linear: np.ndarray) -> np.ndarray:
    lin = np.clip(linear.astype(np.float32), 0.0, 1.0)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def _label(image: np.ndarray, x: int, y: int, text: str, size: int = 13) -> None:
    """Draw `text` (white on a dark box) into the uint8 image at top-left (x, y), through OpenImageIO."""
    import OpenImageIO as oiio

    h, w = image.shape[:2]
    box_w, box_h = min(w - x, 8 * len(text) + 6), size + 4
    if box_w <= 0 or y + box_h > h or x < 0 or y < 0:
        return
    buf = oiio.ImageBuf(oiio.ImageSpec(box_w, box_h, 3, "uint8"))
    oiio.ImageBufAlgo.fill(buf, (0.0, 0.0, 0.0))
    if not oiio.ImageBufAlgo.render_text(buf, 3, size, text, size, "", (1.0, 1.0, 1.0)):
        return  # no font on this machine: the figures carry the same words
    patch = np.asarray(buf.get_pixels(oiio.UINT8)).reshape(box_h, box_w, 3)
    region = image[y:y + box_h, x:x + box_w]
    region[:] = np.maximum((region.astype(np.uint16) * 2 // 5).astype(np.uint8), patch)


def _write(output: Path, image: np.ndarray, figures: dict) -> None:
    if output.suffix.lower() == ".html":
        write_bytes(output, _html_page(output, image, figures).encode())
        return
    with atomic_path(output) as tmp:
        write_png(tmp, image)
    write_json(output.with_suffix(".json"), figures)


def _html_page(output: Path, image: np.ndarray, figures: dict) -> str:
    data = base64.b64encode(png_bytes(image)).decode()
    title = f"envbake preview: {figures['kind']} — {figures['input']}"
    return (f"<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>\n"
            "<style>body{font-family:sans-serif;background:#222;color:#ddd;margin:1em}"
            "img{max-width:100%;image-rendering:pixelated}pre{background:#111;padding:1em;overflow:auto}</style>"
            f"</head><body>\n<h1>{html.escape(title)}</h1>\n"
            f"<img alt=\"{html.escape(figures['kind'])} preview\" src=\"data:image/png;base64,{data}\">\n"
            f"{_html_table(figures)}\n<h2>All numbers</h2>\n<pre>{html.escape(json.dumps(figures, indent=2))}</pre>\n"
            "</body></html>\n")


def _html_table(figures: dict) -> str:
    """The headline numbers as a table: per-roughness errors (IBL) or per-panel fractions (SDF)."""
    if figures["kind"] == "ibl":
        head = ("<tr><th>material</th><th>roughness</th><th>error of the mean luminance</th><th>per pixel</th>"
                f"<th>per pixel, n.v &lt; {GRAZING_NV:g}</th><th>per pixel, n.v &ge; {GRAZING_NV:g}</th></tr>")
        rows = "".join(f"<tr><td>{m}</td><td>{e['roughness']:.3f}</td><td>{100 * e['relative_error']:.2f} %</td>"
                       f"<td>{100 * e['pixel_error']:.2f} %</td><td>{100 * e['grazing_pixel_error']:.2f} %</td>"
                       f"<td>{100 * e['interior_pixel_error']:.2f} %</td></tr>"
                       for m in ("metal", "dielectric") for e in figures[m])
    elif figures["kind"] == "sdf":
        head = "<tr><th>panel</th><th>partial shadow</th><th>full shadow</th><th>differs from hard</th></tr>"
        rows = "".join(f"<tr><td>{n}</td><td>{100 * e['penumbra_fraction']:.2f} %</td>"
                       f"<td>{100 * e['shadow_fraction']:.2f} %</td><td>{100 * e['differs_from_hard']:.2f} %</td></tr>"
                       for n, e in figures["panels"].items())
    else:
        head = "<tr><th>channel</th><th>meaning</th><th>min</th><th>max</th></tr>"
        rows = "".join(f"<tr><td>{c}</td><td>{html.escape(e['meaning'])}</td><td>{e['min']:.4f}</td>"
                       f"<td>{e['max']:.4f}</td></tr>" for c, e in figures["channels"].items())
    return f"<table border=\"1\" cellpadding=\"4\">{head}{rows}</table>"


def _read_levels(path: Path, kind: str) -> list[np.ndarray]:
    """The texture's levels in envbake's layout (an EXR cube resampled from its N x 6N strip), all finite."""
    data = containers.read(path)
    if data.kind != kind:
        raise InputError(path, f"is a {data.kind} texture, the preview needs a {kind} texture")
    if data.texture is None:
        raise InputError(path, f"holds {data.format} texels, which envbake does not decode")
    levels = [np.asarray(level, np.float32) for level in data.texture.levels]
    bad = sum(int(np.count_nonzero(~np.isfinite(level))) for level in levels)
    if bad:
        raise InputError(path, f"holds {bad} NaN or infinite values")
    return levels


def _rgba(level: np.ndarray) -> np.ndarray:
    if level.shape[-1] == 4:
        return np.ascontiguousarray(level, np.float32)
    out = np.zeros(level.shape[:-1] + (4,), np.float32)
    out[..., :level.shape[-1]] = level
    return out


def _read_json(path: Path) -> dict:
    """The JSON object in `path`, strictly: NaN, Infinity and numbers beyond float range are refused."""
    try:
        record = json.loads(path.read_text(), parse_constant=_refuse_constant, parse_float=_finite_float)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not readable JSON ({exc})") from None
    except ValueError as exc:  # from the two hooks, or an integer of more than 4300 digits
        raise InputError(path, f"is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise InputError(path, "is not a JSON object")
    return record


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is beyond float range")
    return value
