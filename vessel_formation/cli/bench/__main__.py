"""``python -m vessel_formation.cli.bench``: the bench command (its child workers too)."""
import sys

from vessel_formation.cli.bench import main

sys.exit(main())
