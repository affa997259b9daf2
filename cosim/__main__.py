from l1_pneumatic_cosim.cli import main

raise SystemExit(main())
