"""Bounds of the refinement's options, kept free of imports so that the
command line's parser can name them without loading Warp."""

#: Largest bending or volume weight taken (the defaults are 0.1 and 0.01; far above this the
#: terms' scale overflows and every step is dropped, which would return the ARAP frame silently).
MAX_WEIGHT = 1e6
#: Most Gauss-Newton steps a frame takes (each adds launches to the frame, and on CUDA to its graph).
MAX_ITERATIONS = 100
