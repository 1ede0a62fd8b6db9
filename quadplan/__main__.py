from quadplan.cli import main

raise SystemExit(main())
