"""What runs once per morph: affine fits and polar decompositions, the robust treatment of faces, rotation branches, the system matrix."""
