"""``python -m resdob.dynamics [point car f110] [--duration-s S] [--dt-s S] [--seed N]``: print the sysid fits."""

from resdob.dynamics.sysid import main

raise SystemExit(main())
