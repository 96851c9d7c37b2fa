"""``python -m pamcert`` entry point."""

import sys

from pamcert.cli import main

sys.exit(main())
