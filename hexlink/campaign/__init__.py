"""Campaigns: many flights over a grid or a random sample, on a vectorised kernel, in-process or as SITL pairs."""
