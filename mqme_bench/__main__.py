"""``python -m mqme_bench``: the ``mqme-bench`` command line (``mqme_bench.cli``)."""

import sys

from mqme_bench.cli import main

sys.exit(main())
