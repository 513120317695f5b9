"""``python -m lit_attention ...`` is the ``lit-attention`` command."""

import sys

from lit_attention.cli import main

if __name__ == "__main__":
    sys.exit(main())
