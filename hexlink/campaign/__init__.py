"""Campaigns at scale: many flights over a grid or a random sample into one table, flown by the vectorised flight
kernel (``kernel``), the per-vehicle loop or real SITL pairs; tuning from their results (``tune``)."""
