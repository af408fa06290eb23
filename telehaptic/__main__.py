from telehaptic.cli import main

raise SystemExit(main())
