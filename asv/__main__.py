from asv.cli import main

raise SystemExit(main())
