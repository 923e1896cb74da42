"""The ``warpmorph`` command line: the parser, one module per command, and signal handling."""
