"""``python -m ltlfbt``."""

from ltlfbt.cli import main

raise SystemExit(main())
