"""What runs every frame: the per-face shares, the gather of g(t) in the solver's order, the scatter back."""
