"""`python -m camon.dashboard`: the same as `camon dashboard`."""

import sys

from camon.cli import main

if __name__ == "__main__":
    sys.exit(main(["dashboard", *sys.argv[1:]]))
