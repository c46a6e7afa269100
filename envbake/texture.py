"""texture: the in-memory texture every stage returns and every container writer takes.

Levels are float32 numpy arrays (or, for the half formats, float16 ones already encoded as
formats.to_half does), level 0 first, channels last:
  2d   (height, width, C)
  cube (6, N, N, C), faces +X, -X, +Y, -Y, +Z, -Z, row 0 first in memory (see envbake.cube)
  3d   (depth, height, width, C), x fastest in memory, then y, then z
The texel format (and so the channel count C) is named by a key of envbake.formats.FORMATS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .formats import FORMATS

KINDS = ("2d", "cube", "3d")


@dataclass
class Texture:
    kind: str
    levels: list[np.ndarray]
    format: str
    metadata: dict = field(default_factory=dict)  # extra key/value data for containers that hold it

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"texture kind must be one of {KINDS}, not {self.kind!r}")
        fmt = FORMATS[self.format]
        rank = {"2d": 3, "cube": 4, "3d": 4}[self.kind]
        for i, level in enumerate(self.levels):
            if level.ndim != rank or level.shape[-1] != fmt.channels:
                raise ValueError(f"level {i} has shape {level.shape}; {self.kind} {self.format} "
                                 f"needs rank {rank} with {fmt.channels} channels")
            if self.kind == "cube" and (level.shape[0] != 6 or level.shape[1] != level.shape[2]):
                raise ValueError(f"cube level {i} must be (6, N, N, C), not {level.shape}")

    @property
    def width(self) -> int:
        return int(self.levels[0].shape[-2])

    @property
    def height(self) -> int:
        return int(self.levels[0].shape[-3])

    @property
    def depth(self) -> int:
        return int(self.levels[0].shape[0]) if self.kind == "3d" else 0

    @property
    def faces(self) -> int:
        return 6 if self.kind == "cube" else 1

    @property
    def channels(self) -> int:
        return FORMATS[self.format].channels
