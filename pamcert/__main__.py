"""``python -m pamcert`` entry point."""

import sys

from pamcert.cli.app import main

if __name__ == "__main__":
    sys.exit(main())
