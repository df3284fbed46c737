"""Plans: missions, fences and rally points (``items``: the types, the accepted commands, one item's checks)."""
