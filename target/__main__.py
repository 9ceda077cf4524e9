import sys

from target.main import main

sys.exit(main())
