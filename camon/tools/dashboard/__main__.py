"""`python -m camon.tools.dashboard`: the same as `camon dashboard`."""

import sys

from camon.tools.cli import main

if __name__ == "__main__":
    sys.exit(main(["dashboard", *sys.argv[1:]]))
