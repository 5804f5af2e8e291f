"""Headless rendering: one OpenGL pass for colour, depth, ids and NOCS; sensor noise; textures."""
