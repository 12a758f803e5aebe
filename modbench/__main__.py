import sys

from modbench.cli import main

sys.exit(main())
