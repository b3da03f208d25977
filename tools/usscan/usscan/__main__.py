"""``python -m usscan``: the same as the ``usscan`` console script."""
import sys

from .cli import main

sys.exit(main())
