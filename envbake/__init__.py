"""envbake: offline baking of image-based lighting and mesh signed distance fields, in OpenCL.

    import envbake
    envbake.cubemap("sky.exr", "sky_cube.ktx2", envbake.CubemapOptions(face_size=512))
    envbake.prefilter("sky.exr", "sky_ibl", envbake.PrefilterOptions(face_size=256))
    envbake.sdf("bunny.obj", "bunny_sdf.ktx2", envbake.SdfOptions(resolution=128))
    envbake.build("envbake.toml", envbake.BuildOptions(jobs=4, cache="/mnt/bake-cache"))

Each stage is a module of the same name (envbake.cubemap, envbake.prefilter, envbake.lut,
envbake.sdf, envbake.build) holding its function, options dataclass and result. Importing
`envbake` loads none of them; each loads on first use. The stage modules are callable: calling
envbake.cubemap(...) calls envbake.cubemap.cubemap(...), so `envbake.cubemap` is both the function
of the API and the module `import envbake.cubemap as cm` names (one name cannot be two objects).
"""

import importlib
import sys
import types

__version__ = "0.1.0"

from .stages import STAGES  # noqa: E402  (the table imports no numpy)

# public name -> (module, attribute): each stage of envbake.stages' table, its options type, and build
_API = {
    **{name: (name, name) for name in STAGES},
    **{stage.options.__name__: ("options", stage.options.__name__) for stage in STAGES.values()},
    "build": ("build", "build"), "BuildOptions": ("build", "BuildOptions"),
}
_STAGES = {name for name, (module, attr) in _API.items() if name == module == attr}

__all__ = ["__version__", *_API]


class _Stage(types.ModuleType):
    """A stage module that can be called as its own main function."""

    def __call__(self, *args, **kwargs):
        return getattr(self, self.__name__.rpartition(".")[2])(*args, **kwargs)


class _Package(types.ModuleType):
    def __setattr__(self, name, value):
        # The import system binds each submodule on the package; make the stage ones callable.
        if name in _STAGES and isinstance(value, types.ModuleType) and not isinstance(value, _Stage):
            value.__class__ = _Stage
        super().__setattr__(name, value)


def __getattr__(name):
    if name not in _API:
        raise AttributeError(f"module 'envbake' has no attribute '{name}'")
    module_name, attr = _API[name]
    module = importlib.import_module(f".{module_name}", __name__)
    return module if name in _STAGES else getattr(module, attr)


def __dir__():
    return sorted(set(globals()) | set(_API))


sys.modules[__name__].__class__ = _Package
