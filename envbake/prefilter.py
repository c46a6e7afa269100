"""prefilter: split-sum image-based lighting — a GGX/Beckmann prefiltered specular cube (one mip
level per roughness), a diffuse irradiance cube (E/π) and SH9 coefficients, from one HDRI.

    import envbake.prefilter as pf
    result = pf.prefilter("sky.exr", "sky_ibl", pf.PrefilterOptions(face_size=256, ndf="ggx"))
    result.paths["specular"]        # sky_ibl/specular.ktx2; result.manifest is sky_ibl/manifest.json

Level k of L has perceptual roughness r = k / (L - 1) and α = r² (glTF-IBL-Sampler's mapping, so a
shader reads lod = r·(L - 1)); level 0 is the unfiltered cube. Every output texel approximates
    Σ L(l)·D(h)·max(n·l, 0)·Ω(l) / Σ D(h)·max(n·l, 0)·Ω(l)   over the source texels l, h = normalize(n + l).

How: the source cube is split into a bounded "rest" (every texel's luminance clamped to a threshold)
and the excess of the few brightest texels (the "sun" list, at most MAX_SUN_TEXELS). The sun's
excess is summed exactly for every output texel, so a 3·10⁴ sun makes no fireflies and its far GGX
tail is exact. The rest is filtered per level by the cheapest method that meets the accuracy bars
(see _plan_level): an exact whole-sphere sum against a small rest mip where the lobe is wide and the
output small (rough levels), and a multi-scale "cascade" sum for the fine levels — the same sum with
the lobe split by a smooth partition of unity into caps around n, the peak summed over a fine mip
and the wide GGX tail over coarser ones, each cap culled to its bounding box on every face (cmft's
windowing, made exact for long tails). A coarse scale's term vanishes near n, so it varies slowly
with n: it is evaluated on a coarser output cube and read back with seamless bicubic filtering
(the idea of a fast multipole sum: far texels are seen at low resolution from a coarse grid).
Beckmann's lobe has no long tail: its fine levels are one exact "window" sum over the cap outside
which D is below e^-9 of its peak. Filtered importance sampling (Křivánek & Colbert 2008:
Hammersley NDF samples, each read from the rest mip chosen by its pdf against the texel solid
angle) is kept as method="fis": cheaper, but at affordable sample counts its noise breaks the error
bars on high-contrast HDRIs. Irradiance is the exact cosine sum over every texel of the rest (at most
IRRADIANCE_ROWS across) plus the sun list, in one look-up per texel row that the terminator crosses:
unclamped, the cosine is linear in l, so the lit texels of a row sum to n · (a prefix sum of L·l·Ω).
SH9 projects the full source cube with exact texel solid angles.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import ibl_writers, runtime
from .constants import LUMINANCE, NDF_IDS
from .cubemap import bake, inf_value_for
from .fileio import write_json
from .options import PREFILTER_DEFAULTS, PrefilterOptions, check_prefilter as check_options
from .prefilter_plan import MAX_SUN_TEXELS, plan_level as _plan_level, roughness_of  # numpy-free (envbake.cost)
from .sh import IRRADIANCE_BAND, SH9_BASIS, SH9_SCALE
from .stages import STAGES, open_input, source_path
from .texture import Texture

log = logging.getLogger("envbake")
Progress = Callable[[int, int], None]  # (done, total) in work units



IRRADIANCE_SIZE = 32       # face size of the irradiance cube
IRRADIANCE_ROWS = 256      # irradiance: the largest rest mip it sums over (a larger one changes no float32 result)
SUN_CONTRAST = 16.0        # texels brighter than this x the median luminance go (partly) to the sun list
SUN_RESCUE_CONTRAST = 1e4  # a rest brighter than this x the median: a longer sun list
LOD_BIAS = -1.0            # FIS mip offset from the pdf footprint: Colbert & Křivánek use +1, which blurs


@dataclass
class PrefilterResult:
    paths: dict[str, Path]
    textures: dict[str, Texture]
    manifest: dict
    sh9: dict = field(default_factory=dict)


def prefilter(source, output_dir=None, options: PrefilterOptions = PREFILTER_DEFAULTS,
              progress: Progress | None = None) -> PrefilterResult:
    """Read `source` (a path or an Environment) and write its prefiltered IBL set into `output_dir`
    (default `<stem>_ibl`): specular.<ext>, irradiance.<ext>, skybox.<ext> with `skybox`, manifest.json;
    with a preset, the engine's own files instead (envbake.presets.PRESETS, envbake.ibl_writers)."""
    levels_count = check_options(options)
    stage = STAGES["prefilter"]
    preset = stage.presets[options.preset] if options.preset is not None else None
    if preset is None:
        paths = ibl_writers.folder_outputs(source_path(source), output_dir, options.container)
        roughness = [roughness_of(k, levels_count) for k in range(levels_count)]
    else:
        paths = ibl_writers.preset_outputs(source_path(source), output_dir, preset)
        roughness = preset.roughness(options.face_size)
    # an engine's files hold at most float11's range
    inf_format = options.format if preset is None else "b10g11r11"
    env = open_input(stage, source, options, list(paths.values()), inf_value=inf_value_for(inf_format))
    step = _Steps(progress, len(roughness) + (2 if preset else 3))
    chain = bake(env, options.face_size, mips=True, rotate=options.rotate, device=options.device)
    step()
    split = split_sun(chain[0], device=options.device)
    specular = bake_specular(chain, options.ndf, samples=options.samples, device=options.device, split=split,
                             progress=lambda done, total: step(), method=options.method, roughness=roughness)
    if preset is not None:
        return _write_preset(preset, paths, specular, roughness, options, step)
    irradiance = bake_irradiance(chain, options.device, split=split) if options.irradiance else None
    sh = project_sh9(chain[0], options.device)  # level 0: a mip holds a sun spread over its neighbours
    step()
    written = ibl_writers.write_folder(paths, env, chain, specular, irradiance, options)
    manifest = ibl_writers.folder_manifest(env, options, written.paths, level_records(options, levels_count),
                                           IRRADIANCE_SIZE, {"basis": SH9_BASIS, **sh})
    written.paths["manifest"] = write_json(paths["manifest"], manifest)
    step()
    log.debug("prefilter: wrote %s", ", ".join(str(p) for p in written.paths.values()))
    return PrefilterResult(written.paths, written.textures, manifest, sh)


def _write_preset(preset, paths: dict, specular: list[np.ndarray], roughness: list[float],
                  options: PrefilterOptions, step) -> PrefilterResult:
    """An engine's IBL files: every cube turned into the engine's frame, the irradiance SH (of level
    0 in that frame, so its coefficients are too) in the engine's convention."""
    from .presets import reframe

    frame = preset.matrix()
    specular = [reframe(level, frame) for level in specular]
    sh = project_sh9(specular[0], options.device)
    texture = ibl_writers.write_preset(preset, paths, specular, sh["irradiance"], options.format, options.quality)
    step()
    manifest = {"preset": preset.name, "files": {k: str(v) for k, v in paths.items()},
                "roughness": roughness, "sh9": {"basis": SH9_BASIS, "frame": "engine", **sh}}
    return PrefilterResult(paths, {"specular": texture}, manifest, sh)


def level_records(options: PrefilterOptions, levels: int) -> list[dict]:
    """The manifest's record of each specular level: size, roughness and how it was filtered."""
    n = options.face_size
    records = []
    for k in range(levels):
        r = roughness_of(k, levels)
        entry = {"level": k, "size": n >> k, "roughness": r, "alpha": r * r, "method": "mirror"}
        if k:
            plan = _plan_level(k, n >> k, r * r, options.samples, n, options.method, options.ndf)
            details = {"fis": {"samples": plan.samples}, "exact": {"source_mip_size": plan.mip_size},
                       "window": {"source_mip_size": plan.mip_size, "cap_radians": plan.radius},
                       "cascade": {"scales": [{"mip_size": m, "cap_radians": r, "output_size": size}
                                               for m, r, size in plan.scales]}}
            entry.update({"method": plan.method, **details[plan.method]})
        records.append(entry)
    return records


# ---------------------------------------------------------------------------------------------
# Stages the tests reach directly


@dataclass
class SunSplit:
    """The source cube split as rest + sun: `rest` (6, N, N, 4) with luminance <= threshold, and the
    sun list: unit directions + solid angle (K, 4) and excess radiance (K, 4)."""
    rest: np.ndarray
    sun_dir: np.ndarray
    sun_rgb: np.ndarray
    threshold: float
    _chains: dict = field(default_factory=dict, repr=False)

    def rest_chain(self, device: str | None = None) -> "_RestChain":
        """The rest's mip chain on the device (built once, shared by the specular and irradiance stages)."""
        if device not in self._chains:
            self._chains[device] = _rest_chain(runtime.get(device), self.rest)
        return self._chains[device]

    def sun_buffers(self, device: str | None = None):
        """(directions, radiance, count) of the sun list on the device, padded with zero-solid-angle
        entries to a multiple of four (the kernels read four at a time; at least four)."""
        rt = runtime.get(device)
        count = max(4, -(-len(self.sun_dir) // 4) * 4)
        dirs, rgb = np.zeros((count, 4), np.float32), np.zeros((count, 4), np.float32)
        dirs[:len(self.sun_dir)], rgb[:len(self.sun_rgb)] = self.sun_dir, self.sun_rgb
        dirs[len(self.sun_dir):, 2] = 1.0  # a unit direction, weight zero
        return rt.to_device(dirs), rt.to_device(rgb), np.int32(count)


def split_sun(cube: np.ndarray, device: str | None = None, max_texels: int = MAX_SUN_TEXELS,
              contrast: float = SUN_CONTRAST) -> SunSplit:
    """Clamp the brightest texels of `cube` to a luminance threshold; their excess becomes the sun list.

    The threshold is contrast x the median luminance, raised so at most `max_texels` texels exceed it;
    where that leaves the rest above SUN_RESCUE_CONTRAST x the median (lights of 10⁴-10⁶ x a dark
    studio's median), the list doubles up to 4 x `max_texels`.
    """
    n = cube.shape[1]
    lum = cube[..., :3] @ LUMINANCE
    flat = lum.ravel()
    median = float(np.median(flat))
    threshold = contrast * median
    limit = max_texels
    while flat.size > limit:
        kth = float(np.partition(flat, flat.size - limit - 1)[flat.size - limit - 1])
        if kth <= SUN_RESCUE_CONTRAST * median or limit >= 4 * max_texels:
            threshold = max(threshold, kth)
            break
        limit *= 2
    threshold = max(threshold, 1e-30)
    bright = np.flatnonzero(flat > threshold)
    rest = cube.copy()
    if bright.size == 0:
        return SunSplit(rest, np.zeros((0, 4), np.float32), np.zeros((0, 4), np.float32), threshold)
    keep = (threshold / flat[bright]).astype(np.float32)
    flat_rest = rest.reshape(-1, 4)
    excess = flat_rest[bright].copy()
    flat_rest[bright, :3] *= keep[:, None]
    excess[:, :3] -= flat_rest[bright, :3]
    excess[:, 3] = 0.0
    table = texel_table(n, device).reshape(-1, 4)
    return SunSplit(rest, np.ascontiguousarray(table[bright]), np.ascontiguousarray(excess), threshold)


def bake_specular(chain: list[np.ndarray], ndf: str = "ggx", levels: int | None = None, samples: int = 64,
                  device: str | None = None, split: SunSplit | None = None,
                  progress: Progress | None = None, method: str = "auto",
                  roughness: list[float] | None = None) -> list[np.ndarray]:
    """Specular levels (6, n, n, 4) float32 from a source cube chain (level 0 first, down to 1 x 1).
    method "auto" picks exact or cascade sums per level; "fis" allows filtered importance sampling.
    `roughness`: each level's perceptual roughness (α = r²; an engine preset's mapping), default
    roughness_of(k, levels); level 0 is always the unfiltered cube."""
    n0 = chain[0].shape[1]
    levels = len(roughness) if roughness else (levels or int(math.log2(n0)))
    roughness = roughness or [roughness_of(k, levels) for k in range(levels)]
    split = split or split_sun(chain[0], device)
    out_levels = [chain[0].copy()]
    if progress:
        progress(1, levels)
    for k in range(1, levels):
        out_levels.append(bake_level(split, ndf, k, levels, samples, n0, device, method, roughness[k]))
        if progress:
            progress(k + 1, levels)
    return out_levels


def bake_level(split: SunSplit, ndf: str, k: int, levels: int, samples: int, n0: int,
               device: str | None = None, method: str = "auto", roughness: float | None = None) -> np.ndarray:
    """Specular level k of `levels` (k >= 1) of an n0-face source, by the method _plan_level picks, at
    perceptual roughness `roughness` (default roughness_of(k, levels))."""
    rt = runtime.get(device)
    rest_chain = split.rest_chain(device)
    sun_dir, sun_rgb, sun_count = split.sun_buffers(device)
    n = n0 >> k
    alpha = (roughness_of(k, levels) if roughness is None else roughness) ** 2
    a2 = np.float32(alpha * alpha)
    lobe = np.int32(NDF_IDS[ndf])  # kernels/prefilter.cl: LOBE_GGX = NDF_GGX, LOBE_BECKMANN = NDF_BECKMANN
    norm = np.float32(lobe_integral(ndf, alpha))
    out = rt.empty(6 * n * n * 16)
    plan = _plan_level(k, n, alpha, samples, n0, method, ndf)
    if plan.method in ("cascade", "window"):
        # Each scale's partial sums on its own (coarser) output cube, then one combining pass; a
        # window is one scale, a hard-edged cap on one mip.
        index = {lv.shape[1]: i for i, lv in enumerate(rest_chain.levels)}
        scales = plan.scales if plan.method == "cascade" else ((plan.mip_size, plan.radius, n),)
        offsets = np.cumsum([0] + [6 * size * size for _, _, size in scales])
        partials = rt.empty(int(offsets[-1]) * 16)
        planes, stride = rest_chain.planes(device)
        prev = _NO_CAP
        for (m, radius, size), start in zip(scales, offsets):
            cap = _cap(radius, hard=plan.method == "window")
            rt.run("prefilter_scale", (size, size, 6), planes, np.int32(stride),
                   np.int32(rest_chain.offsets[index[m]]), np.int32(m), cap, prev, lobe, a2, np.int32(size),
                   partials, np.int32(start), local_size=runtime.face_tile(size))
            prev = cap
        parts = np.array([[start, size] for (_, _, size), start in zip(scales, offsets)], np.int32)
        rt.run("prefilter_combine", (n, n, 6), partials, rt.to_device(parts), np.int32(len(parts)),
               lobe, a2, sun_dir, sun_rgb, sun_count, np.int32(n), out)
    elif plan.method == "exact":
        table = rt.to_device(texel_table(plan.mip_size, device))
        values = rt.to_device(rest_chain.levels[int(math.log2(n0 // plan.mip_size))])
        rt.run("prefilter_exact", (n, n, 6), table, values, np.int32(6 * plan.mip_size ** 2), lobe, a2, norm,
               sun_dir, sun_rgb, sun_count, np.int32(n), out)
    else:
        h, mips = fis_samples(ndf, alpha, plan.samples, n0)
        rt.run("prefilter_fis", (n, n, 6), rest_chain.buffer, rest_chain.mips,
               rt.to_device(h), rt.to_device(mips), np.int32(len(h)), lobe, a2, norm,
               sun_dir, sun_rgb, sun_count, np.int32(n), out)
    return rt.to_host(out, (6, n, n, 4))


def bake_irradiance(chain: list[np.ndarray], device: str | None = None, split: SunSplit | None = None,
                    size: int = IRRADIANCE_SIZE) -> np.ndarray:
    """Irradiance cube (6, size, size, 4) of E/π: the exact cosine sum over every texel of the rest
    (at most IRRADIANCE_ROWS across a face) by per-row prefix sums of L·l·Ω, plus the sun list."""
    rt = runtime.get(device)
    n0 = chain[0].shape[1]
    split = split or split_sun(chain[0], device)
    m = min(IRRADIANCE_ROWS, n0)
    rest_chain = split.rest_chain(device)
    level = int(math.log2(n0 // m))
    rows = rt.empty(6 * (m + 1) ** 2 * 48)  # 6m rows of m + 1 moment prefix sums, 6 faces of m + 1 row sums; 3 float4 each
    rt.run("irradiance_row_sums", (m, 6), rt.to_device(texel_table(m, device)), rest_chain.buffer,
           np.int32(rest_chain.offsets[level]), np.int32(m), rows)
    rt.run("irradiance_face_sums", (6,), np.int32(m), rows, local_size=(1,))
    sun_dir, sun_rgb, sun_count = split.sun_buffers(device)
    out = rt.empty(6 * size * size * 16)
    rt.run("irradiance_rows", (size, size, 6), rows, np.int32(m), sun_dir, sun_rgb, sun_count,
           np.int32(size), out)
    return rt.to_host(out, (6, size, size, 4))


def project_sh9(cube: np.ndarray, device: str | None = None) -> dict:
    """SH9 of a cube (6, N, N, C): {"radiance": 9 x RGB projection, "irradiance": 9 x RGB with
    diffuse = albedo x Σ c_i Y_i(n) (E/π: bands scaled by 1, 2/3, 1/4)}."""
    rt = runtime.get(device)
    n = cube.shape[1]
    rgba = np.ascontiguousarray(cube[..., :4] if cube.shape[-1] >= 4 else
                                np.concatenate([cube, np.zeros(cube.shape[:-1] + (4 - cube.shape[-1],), np.float32)], -1),
                                dtype=np.float32)
    out = rt.empty(6 * n * 9 * 16)
    rt.run("project_sh9_rows", (6 * n,), rt.to_device(rgba), rt.to_device(texel_table(n, device)),
           rt.to_device(np.array(SH9_SCALE, np.float32)), np.int32(n), out)
    rows = rt.to_host(out, (6 * n, 9, 4)).astype(np.float64)
    radiance = rows.sum(axis=0)[:, :3]
    band = np.array(IRRADIANCE_BAND)
    irradiance = radiance * band[:, None]
    return {"radiance": radiance.tolist(), "irradiance": irradiance.tolist()}



@functools.lru_cache(maxsize=256)
def lobe_integral(ndf: str, alpha: float) -> float:
    """∫ D(h) max(n·l, 0) dω_l for n = v: the sum a texel's weights approach (the sun list divides by it)."""
    # dω_l = 4 (n·h) dω_h and n·l = 2 (n·h)² - 1. Midpoint rule in ln θ_h over [1e-6 α, π/4], which
    # resolves the peak (width α) as well as the tail; the piece below 1e-6 α holds < 1e-12 of the mass.
    count = 20_000
    lo, hi = math.log(1e-6 * alpha), math.log(math.pi / 4)
    step = (hi - lo) / count
    theta = np.exp(lo + (np.arange(count) + 0.5) * step)
    c = np.cos(theta)
    integrand = ndf_values(ndf, alpha, c) * (2 * c * c - 1) * 4 * c * 2 * math.pi * np.sin(theta) * theta
    return float(integrand.sum() * step)


def ndf_values(ndf: str, alpha: float, cos_h):
    """D(h) of GGX or Beckmann at cos θ_h (numpy, float64)."""
    c2 = np.asarray(cos_h, np.float64) ** 2
    a2 = alpha * alpha
    if ndf == "ggx":
        return a2 / (math.pi * (c2 * (a2 - 1) + 1) ** 2)
    tan2 = (1 - c2) / np.maximum(c2, 1e-300)
    return np.exp(-tan2 / a2) / (math.pi * a2 * c2 * c2)


def fis_samples(ndf: str, alpha: float, samples: int, source_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Hammersley half-vectors of the NDF in the tangent frame with their n·l weight (K, 4) float32, and
    per sample the rest mip it reads (K,) int32; samples with n·l <= 0 are dropped."""
    i = np.arange(samples, dtype=np.float64)
    u1 = (i + 0.5) / samples
    u2 = _radical_inverse(np.arange(samples, dtype=np.uint32))
    a2 = alpha * alpha
    if ndf == "ggx":
        cos2 = (1 - u1) / (1 + (a2 - 1) * u1)
    else:
        cos2 = 1 / (1 - a2 * np.log(1 - u1))
    cos_h = np.sqrt(cos2)
    sin_h = np.sqrt(np.maximum(0, 1 - cos2))
    phi = 2 * math.pi * u2
    nl = 2 * cos2 - 1
    keep = nl > 0
    h = np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h, nl], -1)[keep]
    # pdf of l for n = v is D(h) / 4; a sample stands for the solid angle 1 / (samples · pdf).
    pdf = ndf_values(ndf, alpha, cos_h[keep]) / 4
    texel = 4 * math.pi / (6 * source_size ** 2)
    lod = np.clip(0.5 * np.log2(1 / (samples * pdf * texel)) + LOD_BIAS, 0, math.log2(source_size))
    return h.astype(np.float32), np.round(lod).astype(np.int32)


def texel_table(n: int, device: str | None = None) -> np.ndarray:
    """(6, n, n, 4) float32: unit texel-centre direction and exact solid angle of every texel (read-only)."""
    key = (n, device)
    if key not in _TABLES:
        rt = runtime.get(device)
        out = rt.empty(6 * n * n * 16)
        rt.run("cube_texel_table", (n, n, 6), np.int32(n), out)
        table = rt.to_host(out, (6, n, n, 4))
        table.flags.writeable = False
        _TABLES[key] = table
    return _TABLES[key]


_TABLES: dict = {}


# ---------------------------------------------------------------------------------------------
# Helpers


_NO_CAP = np.array([3.0, 2.0, 0.0, 1.0], np.float32)  # "previous scale" of the first: s_(-1) = 0


def _cap(radius: float | None, hard: bool = False) -> np.ndarray:
    """(cos(R / 2), cos R, sin R, 1 / (cos(R / 2) - cos R)) of a cascade cap; None: the whole sphere;
    hard: weight 1 up to R (a window's edge, where the lobe is negligible)."""
    if radius is None:
        return np.array([-2.0, -3.0, 0.0, 1.0], np.float32)
    lo, hi = math.cos(radius), math.cos(radius / 2)
    if hard:
        return np.array([lo, lo, math.sin(radius), 1e30], np.float32)
    return np.array([hi, lo, math.sin(radius), 1.0 / (hi - lo)], np.float32)


@dataclass
class _RestChain:
    buffer: object          # every mip of the rest, level 0 first, concatenated
    mips: object            # int2 (offset, size) per mip, on the device
    levels: list[np.ndarray]
    offsets: list[int]      # texel offset of each mip in `buffer`
    _planes: dict = field(default_factory=dict)

    def planes(self, device: str | None = None):
        """(buffer, stride): every mip's texel directions and solid angles and its radiance as seven
        float planes (x, y, z, Ω, r, g, b), concatenated like `buffer`, on the device; the cascade
        reads them four texels per load."""
        if device not in self._planes:
            table = np.concatenate([texel_table(lv.shape[1], device).reshape(-1, 4) for lv in self.levels])
            rgb = np.concatenate([lv.reshape(-1, 4)[:, :3] for lv in self.levels])
            stride = len(table) + 4  # a four-texel load at a row's end stays inside its plane
            planes = np.zeros((7, stride), np.float32)
            planes[:4, :len(table)] = table.T
            planes[4:, :len(table)] = rgb.T
            self._planes[device] = (runtime.get(device).to_device(planes), stride)
        return self._planes[device]


def _rest_chain(rt, rest: np.ndarray) -> _RestChain:
    """Mip chain of the rest cube (solid-angle weighted 2 x 2 means, the foundation's kernel)."""
    levels = [rest]
    buf = rt.to_device(rest)
    n = rest.shape[1]
    while n > 1:
        half = rt.empty(6 * (n // 2) ** 2 * 16)
        rt.run("cube_downsample", (n // 2, n // 2, 1), buf, np.int32(n), half)
        buf, n = half, n // 2
        levels.append(rt.to_host(buf, (6, n, n, 4)))
    flat = np.concatenate([lv.reshape(-1, 4) for lv in levels])
    offsets = np.cumsum([0] + [lv.shape[1] ** 2 * 6 for lv in levels[:-1]])
    mips = np.array([[o, lv.shape[1]] for o, lv in zip(offsets, levels)], np.int32)
    return _RestChain(rt.to_device(flat), rt.to_device(mips), levels, [int(o) for o in offsets])


def _radical_inverse(bits: np.ndarray) -> np.ndarray:
    """Van der Corput radical inverse in base 2 (the second Hammersley coordinate)."""
    b = bits.astype(np.uint32)
    b = ((b << 16) | (b >> 16)).astype(np.uint32)
    b = (((b & 0x55555555) << 1) | ((b & 0xAAAAAAAA) >> 1)).astype(np.uint32)
    b = (((b & 0x33333333) << 2) | ((b & 0xCCCCCCCC) >> 2)).astype(np.uint32)
    b = (((b & 0x0F0F0F0F) << 4) | ((b & 0xF0F0F0F0) >> 4)).astype(np.uint32)
    b = (((b & 0x00FF00FF) << 8) | ((b & 0xFF00FF00) >> 8)).astype(np.uint32)
    return b.astype(np.float64) / 2.0 ** 32


class _Steps:
    def __init__(self, progress: Progress | None, total: int):
        self.progress, self.total, self.done = progress, total, 0

    def __call__(self):
        self.done += 1
        if self.progress:
            self.progress(min(self.done, self.total), self.total)
