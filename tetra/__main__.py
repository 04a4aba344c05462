import sys

from tetra.cli import main

sys.exit(main())
