from skylane.sim.service import main

raise SystemExit(main())
