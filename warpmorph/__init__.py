"""warpmorph: linear and as-rigid-as-possible morphs between conforming
triangle meshes, with the per-face work in NVIDIA Warp kernels."""

from .runtime import init_warp

init_warp()

from .arap import ARAPMorph  # noqa: E402
from .errors import InvertedFacesWarning, MeshError  # noqa: E402
from .io import load_mesh, load_pair  # noqa: E402
from .keyframes import KeyframeMorph  # noqa: E402
from .linear import LinearMorph  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ARAPMorph",
    "InvertedFacesWarning",
    "KeyframeMorph",
    "LinearMorph",
    "MeshError",
    "load_mesh",
    "load_pair",
]
