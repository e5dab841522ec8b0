from sb3_r2.experiments.cli import console_main

raise SystemExit(console_main())
