"""Testing aids that ship with hexlink: the pytest plugin with the ``sitl`` fixture (``pytest_plugin``, registered
as a ``pytest11`` entry point: docs/testing.md), the sim-link contract checker for any flight controller
(``check_fc``: `hexlink check-fc`), hostile traffic for the links (``junk``, ``strategies``), used by the test
suite, the long fuzzing campaign (``tools/fuzz_link.py``) and anyone testing their own program against bad input,
and ArduPilot's side of the JSON physics link (``ardupilot_peer``), which drives the simulator's JSON backend and
stands in for the arducopter binary where there is none (docs/ardupilot.md)."""
