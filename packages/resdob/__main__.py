"""``python -m resdob`` runs the CLI."""

from resdob.app.cli import main

raise SystemExit(main())
