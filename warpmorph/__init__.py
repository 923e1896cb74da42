"""warpmorph: linear and as-rigid-as-possible morphs between conforming
triangle meshes, with the per-face work in NVIDIA Warp kernels."""

import importlib.util as _importlib_util
import os as _os
import sys as _sys

from .runtime import init_warp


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
init_warp()

from .arap import ARAPMorph  # noqa: E402
from .errors import InvertedFacesWarning, MeshError  # noqa: E402
from .io import load_mesh, load_pair  # noqa: E402
from .keyframes import KeyframeMorph  # noqa: E402
from .linear import LinearMorph  # noqa: E402
from .protocol import Morph  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ARAPMorph",
    "InvertedFacesWarning",
    "KeyframeMorph",
    "LinearMorph",
    "MeshError",
    "Morph",
    "load_mesh",
    "load_pair",
]
