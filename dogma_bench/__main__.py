"""``python -m dogma_bench …``: the command line without the console script.

What ``torchrun -m dogma_bench train …`` runs in each process, and what works in any environment
that has the package but not the ``dogma-bench`` script on its ``PATH``.
"""

import sys

from dogma_bench.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
