"""Campaigns at scale: many flights over a grid or a random sample into one table (``spec``, ``flights``), flown by
an engine (``engines``: the vectorised kernel of ``hexlink.flight``, the per-vehicle loop, real SITL pairs) on a
process pool or Dask (``runner``) into Parquet (``table``), summarised and plotted (``report``); tuning from their
results (``tune``); the commands (``command``)."""
