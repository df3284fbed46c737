import sys

from firmware_model.process import main

sys.exit(main())
