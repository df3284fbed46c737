"""Campaigns at scale: many closed-loop flights at once (the vectorised flight kernel, ``kernel``)."""
