import sys

from swarmgcs.cli.main import main

sys.exit(main())
