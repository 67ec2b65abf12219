from skylane.uav_agent.service import main

raise SystemExit(main())
