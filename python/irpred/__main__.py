import sys

from irpred.cli import main

sys.exit(main())
