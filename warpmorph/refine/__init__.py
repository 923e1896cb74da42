"""Shell-space refinement of ARAP frames: edge lengths and dihedral angles."""
