from hexlink.cli import main

raise SystemExit(main())
