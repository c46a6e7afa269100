"""fileio: atomic writes, so a crash or a bad encode never leaves a half-written output."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(target):
    """Yield a temporary path beside `target`; rename it onto `target` only if the block succeeds."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp" + target.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_bytes(target, data) -> Path:
    """Write `data` (bytes, or a list of bytes-like chunks written in order) to `target` atomically."""
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as f:
            if isinstance(data, (list, tuple)):
                f.writelines(data)  # big levels go out as they are, without a joined copy
            else:
                f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(target)


def write_json(target, obj) -> Path:
    return write_bytes(target, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())
