"""``python -m ncdtruss ...`` (and ``mpiexec -n K python -m ncdtruss ...``) = ``ncdtruss ...``."""
import sys

from .cli import main

sys.exit(main())
