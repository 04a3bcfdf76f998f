"""``python -m dogma_bench.cli …``: the same command line as ``python -m dogma_bench …``."""

import sys

from dogma_bench.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
