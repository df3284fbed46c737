import logging
import os
import sys

from sim.process import main

rc = main()
# Everything is written and closed by now. With numba loaded (the compiled physics) the interpreter's own teardown
# takes about half a second more, so the process leaves without it.
logging.shutdown()
sys.stdout.flush()
sys.stderr.flush()
os._exit(rc)
