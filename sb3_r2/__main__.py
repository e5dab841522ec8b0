from sb3_r2.cli import console_main

raise SystemExit(console_main())
