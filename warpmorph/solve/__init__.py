"""The solvers of H u = g: one factorisation made once, a substitution per frame, and the orderings."""
