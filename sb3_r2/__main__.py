from sb3_r2.cli import main

raise SystemExit(main())
