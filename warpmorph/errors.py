"""Errors and warnings that warpmorph raises."""


class MeshError(ValueError):
    """Input meshes that cannot be morphed; the message names what is wrong and where."""


class InvertedFacesWarning(UserWarning):
    """Faces whose affine fit has a negative determinant (turned inside out)."""
