import sys

from lima.cli import main

sys.exit(main())
