import sys

from sim.process import main

sys.exit(main())
