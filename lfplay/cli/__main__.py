import sys

from lfplay.cli.app import main

sys.exit(main())
