"""Machinery shared by the algorithms and wrappers of sb3-r2."""
