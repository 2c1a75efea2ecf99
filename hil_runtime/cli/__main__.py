"""`python -m hil_runtime.cli`: the `hil` command."""
from . import main

raise SystemExit(main())
