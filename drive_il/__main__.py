import sys

from drive_il.cli import main

sys.exit(main())
