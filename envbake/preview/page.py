"""preview.page: the picture as bytes and pages: tone map, sRGB, labels, the PNG with its JSON of
numbers beside it, or one self-contained HTML page holding both."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from ..fileio import atomic_path, write_bytes, write_json
from ..imageio import png_bytes, write_png


def tonemap(rgb: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear radiance -> uint8 sRGB through Narkowicz's ACES filmic fit, after x 2^exposure."""
    x = np.maximum(rgb.astype(np.float32), 0.0) * np.float32(2.0 ** exposure)
    mapped = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    return srgb8(mapped)


def srgb8(linear: np.ndarray) -> np.ndarray:
    lin = np.clip(linear.astype(np.float32), 0.0, 1.0)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def label(image: np.ndarray, x: int, y: int, text: str, size: int = 13) -> None:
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


def write(output: Path, image: np.ndarray, figures: dict) -> None:
    if output.suffix.lower() == ".html":
        write_bytes(output, html_page(output, image, figures).encode())
        return
    with atomic_path(output) as tmp:
        write_png(tmp, image)
    write_json(output.with_suffix(".json"), figures)


def html_page(output: Path, image: np.ndarray, figures: dict) -> str:
    data = base64.b64encode(png_bytes(image)).decode()
    title = f"envbake preview: {figures['kind']} — {figures['input']}"
    return (f"<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>\n"
            "<style>body{font-family:sans-serif;background:#222;color:#ddd;margin:1em}"
            "img{max-width:100%;image-rendering:pixelated}pre{background:#111;padding:1em;overflow:auto}</style>"
            f"</head><body>\n<h1>{html.escape(title)}</h1>\n"
            f"<img alt=\"{html.escape(figures['kind'])} preview\" src=\"data:image/png;base64,{data}\">\n"
            f"{html_table(figures)}\n<h2>All numbers</h2>\n<pre>{html.escape(json.dumps(figures, indent=2))}</pre>\n"
            "</body></html>\n")


def html_table(figures: dict) -> str:
    """The headline numbers as a table: per-roughness errors (IBL) or per-panel fractions (SDF)."""
    if figures["kind"] == "ibl":
        grazing = figures["grazing_nv"]
        head = ("<tr><th>material</th><th>roughness</th><th>error of the mean luminance</th><th>per pixel</th>"
                f"<th>per pixel, n.v &lt; {grazing:g}</th><th>per pixel, n.v &ge; {grazing:g}</th></tr>")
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
