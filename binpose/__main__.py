import sys

from binpose.cli import main

sys.exit(main())
