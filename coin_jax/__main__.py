"""`python -m coin_jax ...` is `coin-jax ...`."""

import sys

from .cli import main

sys.exit(main())
