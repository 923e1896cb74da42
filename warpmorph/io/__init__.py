"""Files in and out: meshes in, frames, animations and pictures out, and the built-in data."""
