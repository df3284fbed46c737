"""Testing aids that ship with hexlink: hostile traffic for the links (``junk``), used by the test suite, the
long fuzzing campaign (``tools/fuzz_link.py``) and anyone testing their own program against bad input."""
