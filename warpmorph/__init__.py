"""warpmorph: linear and as-rigid-as-possible morphs between conforming
triangle meshes, with the per-face work in NVIDIA Warp kernels."""

import importlib as _importlib
import importlib.util as _importlib_util
import os as _os
import sys as _sys


def _kernels_from_source_tree():
    """Installed, the kernels are ``warpmorph/kernels``; imported straight from a
    source checkout (``python -m pytest`` in the repository puts it first on
    sys.path) they are the sibling ``kernels/`` folder: load that one under the
    same name."""
    if _importlib_util.find_spec(__name__ + ".kernels") is not None:
        return
    folder = _os.path.join(_os.path.dirname(_os.path.dirname(_os.path.abspath(__file__))), "kernels")
    spec = _importlib_util.spec_from_file_location(
        __name__ + ".kernels", _os.path.join(folder, "__init__.py"), submodule_search_locations=[folder]
    )
    module = _importlib_util.module_from_spec(spec)
    _sys.modules[spec.name] = module
    spec.loader.exec_module(module)


_kernels_from_source_tree()

__version__ = "0.3.0"

#: Public name -> the module that defines it. They are imported on first use
#: (PEP 562), so ``import warpmorph`` stays light and the ``warpmorph`` command
#: can set up its signal handling before Warp and trimesh load (about 2 s).
#: Warp is initialised (quietly, kernel cache from ``$WARPMORPH_KERNEL_CACHE``)
#: when ``warpmorph.runtime`` is first imported, before any kernel runs.
_PUBLIC = {
    "ARAPMorph": "arap",
    "InvertedFacesWarning": "errors",
    "KeyframeMorph": "keyframes",
    "LinearMorph": "linear",
    "MeshError": "errors",
    "Morph": "protocol",
    "load_mesh": "io.meshes",
    "load_pair": "io.meshes",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name):
    """A public name, or a submodule (``warpmorph.arap``), imported on first use."""
    module = _PUBLIC.get(name)
    if module is not None:
        value = getattr(_importlib.import_module(f"{__name__}.{module}"), name)
    elif not name.startswith("_") and _importlib_util.find_spec(f"{__name__}.{name}") is not None:
        value = _importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
